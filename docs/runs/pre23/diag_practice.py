"""Diagnostic (after pre-registration 23's runs): does one practice chunk of PPO lower a worker's
greedy success where it already succeeds, and does the learning rate matter?

For each macro-step of a run's plan: greedy success from the chained polish states at its place in
the plan (`plan_pools`, run in turn; the first macro-step: 30 fresh training layouts), then after
each of 3 PPO chunks from those states (as a practice round trains it), at each learning rate;
the same start states each time; rate 0: no training (the measurement repeated).
Usage (on the code of f4a7c53, which has `train_worker`'s `learning_rate`):
PYTHONPATH=WORKTREE_OF_f4a7c53 python diag_practice.py RUN_DIR [CHECKPOINT] > out.txt
"""

from __future__ import annotations

import copy
import sys
from pathlib import Path

import numpy as np

from flatland_tools import runs
from flatland_tools.agents.hierarchy.checkpoint import load_trainer
from flatland_tools.agents.hierarchy.trainer import HRLTrainer, run_worker
from flatland_tools.world import RELEASE

RATES = (0.0, 1e-3, 3e-4, 1e-4)
CHUNKS = 3
FRESH = 30
"""Fresh training layouts of the first macro-step's measurement."""


def greedy_success(trainer: HRLTrainer, key: str, pool: list, seed: int) -> float:
    worker = trainer.workers[key]
    count = FRESH if pool is None else len(pool)
    results = run_worker(trainer.config, worker, worker.macro, pool, seed=seed, in_turn=True, runs=count)
    return float(np.mean([r[0] for r in results]))


def main(run_dir: Path, checkpoint: str) -> None:
    base = load_trainer(runs.load_checkpoint(run_dir, checkpoint), str(run_dir / checkpoint), device="cpu")
    plan = [m for m in base.sequence()]
    node = base.root
    for index, macro in enumerate(plan):
        labels = tuple(m.label for m in plan[:index])
        key = base.worker_key(macro, node)
        reached = base.reached.get((node, base.macro_steps.index(macro)))
        next_node = reached[0] if reached is not None else node
        pool = base.plan_pools.get(labels) if index > 0 else None
        if macro.kind == RELEASE or key not in base.workers or (index > 0 and not pool):
            node = next_node
            continue
        for rate in RATES:
            trainer = copy.deepcopy(base)
            scores = [greedy_success(trainer, key, pool, seed=7)]
            for _ in range(CHUNKS):
                if rate > 0:
                    trainer.train_worker(trainer.workers[key], pool, learning_rate=rate)
                scores.append(greedy_success(trainer, key, pool, seed=7))
            rounded = [round(s, 2) for s in scores]
            where = f"{FRESH} fresh layouts" if pool is None else f"{len(pool)} states"
            print(f"{key} ({where}) rate {rate:g}: greedy success {rounded}", flush=True)
        node = next_node


if __name__ == "__main__":
    main(Path(sys.argv[1]), sys.argv[2] if len(sys.argv) > 2 else "checkpoints/best.pt")
