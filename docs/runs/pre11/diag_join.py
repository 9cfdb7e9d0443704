# Measures each worker with the package's `run_worker` (greedy episodes on validation layouts).
"""Diagnostic (not a result): a run's students and teacher at each macro-step after the first, from
three kinds of start states: polish's plan-pool states (what DAgger trained on), the states the
teacher's own sequence reaches on 100 fresh validation layouts, and those the students' own sequence
reaches there. Usage: python diag_join.py RUN_DIR (with checkpoints/teacher.pt and last.pt)."""

import sys

import numpy as np
import torch

from flatland_tools.agents.hierarchy.checkpoint import load_trainer
from flatland_tools.agents.hierarchy.distill import _sequence_nodes, _start_states, own_start_states
from flatland_tools.agents.hierarchy.trainer import HRLTrainer
from flatland_tools.agents.hierarchy.workers import run_worker
from flatland_tools.spec.layout_ranges import VALIDATION
from flatland_tools.world import MacroStep, WorldState

torch.set_num_threads(1)
run = sys.argv[1]
teacher = load_trainer(torch.load(f"{run}/checkpoints/teacher.pt", weights_only=True))
student = load_trainer(torch.load(f"{run}/checkpoints/last.pt", weights_only=True))
students_states = own_start_states(student, 100, seed=VALIDATION.seed(0))
teachers_states = own_start_states(teacher, 100, seed=VALIDATION.seed(0))


def success(trainer: HRLTrainer, key: str, macro: MacroStep, pool: list[WorldState], episodes: int) -> float:
    """Fraction of `episodes` greedy runs of `trainer`'s worker `key` from `pool` that succeed."""
    runs = run_worker(trainer.config, trainer.workers[key], macro, pool, seed=VALIDATION.seed(200), runs=episodes)
    return float(np.mean([ok for ok, *_ in runs]))


for index, (macro, node) in enumerate(_sequence_nodes(teacher)):
    key = teacher.worker_key(macro, node)
    if key not in teacher.workers or node == teacher.root:
        continue
    pools = {
        "polish's plan pool": _start_states(teacher, node, index, {}) or [],
        "teacher's own states": teachers_states.get(node, []),
        "students' own states": students_states.get(node, []),
    }
    for name, pool in pools.items():
        rates = {who: success(t, key, macro, pool, 60) for who, t in (("student", student), ("teacher", teacher))}
        print(f"{key} from {name} ({len(pool)}): {rates}", flush=True)
