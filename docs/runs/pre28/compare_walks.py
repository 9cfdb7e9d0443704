"""Pre-registration 28's record check: for each teacher given, the distilled walk along its plan
before the change (the `reached` walk of commit a1a8b37) against `sequence_nodes` now
(`agents/hierarchy/plan_places.py`; at 7f4a1c4, where it ran, `distill._sequence_nodes`).

Usage: python docs/runs/pre28/compare_walks.py RUN_DIR... (run directories; the teacher is
checkpoints/teacher.pt, or for a state run checkpoints/last.pt); prints one line per run: "same",
or the worker keys and nodes of both.
"""

from __future__ import annotations

import sys
from pathlib import Path

from flatland_tools import runs
from flatland_tools.agents.hierarchy.checkpoint import load_trainer
from flatland_tools.agents.hierarchy.plan_places import sequence_nodes
from flatland_tools.agents.hierarchy.trainer import HRLTrainer
from flatland_tools.world import RELEASE


def reached_walk(teacher: HRLTrainer) -> list:
    """The walk before the change: each node is where the macro-step before was seen to lead."""
    out, node = [], teacher.root
    for macro in teacher.sequence():
        out.append((macro, node))
        reached = teacher.reached.get((node, teacher.macro_steps.index(macro)))
        if reached is not None and reached[0] != node:
            node = reached[0]
        elif macro.kind != RELEASE:
            break
    return out


def describe(teacher: HRLTrainer, walk: list) -> str:
    return " | ".join(f"{teacher.worker_key(m, n)} from {''.join(map(str, n))}" for m, n in walk)


for run_dir in map(Path, sys.argv[1:]):
    name = "teacher.pt" if (run_dir / "checkpoints" / "teacher.pt").is_file() else "last.pt"
    try:
        teacher = load_trainer(runs.load_checkpoint(run_dir, f"checkpoints/{name}"))
        if teacher.config.inputs != "state":
            raise ValueError(f"{name} is a pixel run's")
    except Exception as error:  # a run of older code, or no teacher
        print(f"{run_dir}: not read ({str(error)[:60]})")
        continue
    before, now = reached_walk(teacher), sequence_nodes(teacher)
    if before == now:
        print(f"{run_dir}: same ({len(now)} macro-steps)")
    else:
        keys = [teacher.worker_key(m, n) for m, n in before if m.kind != RELEASE]
        keys_now = [teacher.worker_key(m, n) for m, n in now if m.kind != RELEASE]
        print(f"{run_dir}: different ({'the same' if keys == keys_now else 'other'} worker keys)")
        print(f"  before: {describe(teacher, before)}")
        print(f"  now:    {describe(teacher, now)}")
