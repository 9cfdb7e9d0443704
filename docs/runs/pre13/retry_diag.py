"""Why a retry rarely rescues an episode: each run's 50 validation episodes at retries 10, and per
episode that failed or retried, its seed, success, control steps and the attempts that failed or
were retries, as (macro-step, attempt, success, control steps).

Usage: ``python docs/runs/pre13/retry_diag.py RUN_DIR [RUN_DIR ...]``
"""

import sys
from pathlib import Path

from flatland_tools.agents.hierarchy.evaluate import LearnedWorker, evaluate_sequence
from flatland_tools.cli.play import load_run_agent

for run in sys.argv[1:]:
    trainer = load_run_agent(Path(run))
    worker = LearnedWorker(trainer.workers, trainer.config.frame_stack, trainer.worker_key)
    result = evaluate_sequence(trainer.config, trainer.sequence(), worker, 50, seed=1_000_000_000, retries=10)
    print(run, result.overall_success)
    for episode in result.per_episode:
        steps = episode["macro_steps"]
        if not episode["success"] or any(m["attempt"] for m in steps):
            shown = [
                (m["macro_step"], m["attempt"], m["success"], m["steps"])
                for m in steps
                if m["attempt"] or not m["success"]
            ]
            print("   ", episode["seed"], episode["success"], episode["steps"], shown)
