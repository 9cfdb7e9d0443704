"""The sweep's driver: Ray (local, or a cluster by address), Ray Tune's Tuner over the trials, and
``Tuner.restore`` when ``SWEEP_DIR`` already holds the sweep, so that re-running the same command
resumes it (finished trials are not run again; Tune retries errored ones from their checkpoints).
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
from pathlib import Path
from typing import Any

from flatland_tools.sweep.plan import SweepPlan, write_plan
from flatland_tools.sweep.progress import read_progress

EXPERIMENT = "tune"
LOCAL_OBJECT_STORE_BYTES = 256 * 1024**2
"""A local Ray's object store (bytes): trials exchange only small reports."""


def stop_on_sigterm() -> None:
    """Make SIGTERM stop the sweep as Ctrl-C does (Tune saves its state and stops the trials).
    Called again after ``ray.init``, whose own handler (it logs and exits) replaces ours."""
    signal.signal(signal.SIGTERM, lambda signum, frame: os.kill(os.getpid(), signal.SIGINT))


def experiment_path(plan: SweepPlan) -> Path:
    """Ray Tune's experiment folder of the sweep (its storage is ``SWEEP_DIR/ray``)."""
    return plan.sweep_dir / "ray" / EXPERIMENT


def run_sweep(plan: SweepPlan, args: argparse.Namespace) -> int:
    """Run (or resume) every trial of `plan`, then write and print the table; returns the exit code:
    0 all finished, 1 some failed, 130 interrupted (re-run the same command to resume)."""
    from flatland_tools import runs

    write_plan(plan)
    lock = runs.RunLock(plan.sweep_dir / "ray")
    try:
        lock.acquire()
    except runs.RunLockedError as exc:
        print(f"error: another flatland-sweep drives this sweep: {exc}", file=sys.stderr)
        return 2
    try:
        tune_errors = _fit(plan, args)
    finally:
        lock.release()
    unfinished = [t.name for t in plan.trials if not read_progress(Path(t.run_dir)).done and t.name not in tune_errors]
    if unfinished:
        print(
            f"interrupted: {len(unfinished)} trial(s) unfinished ({', '.join(unfinished[:8])}); "
            "re-run the same command to resume",
            file=sys.stderr,
        )
        return 130
    from flatland_tools.sweep.table import build_table

    episodes = args.eval_episodes or plan.test_episodes
    markdown, data = build_table(plan, tune_errors, episodes)
    print(markdown)
    print(f"wrote {plan.sweep_dir / 'table.md'} (tensorboard --logdir {plan.sweep_dir / 'tensorboard'})")
    return 1 if any(t["status"] == "failed" for t in data["trials"].values()) else 0


def _fit(plan: SweepPlan, args: argparse.Namespace) -> dict[str, str]:
    """Ray Tune over the trials; returns trial name -> Tune's error for those that failed."""
    # no usage reports (no network here); Tune's legacy output, which verbose=0 silences: the live
    # view is the sweep's own
    for key, value in (("RAY_USAGE_STATS_ENABLED", "0"), ("RAY_DEDUP_LOGS", "0"), ("RAY_AIR_NEW_OUTPUT", "0")):
        os.environ.setdefault(key, value)
    import ray
    from ray import tune

    from flatland_tools.sweep.live import LiveView, QuietTrialFailures
    from flatland_tools.sweep.trial import run_trial

    options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "logging_level": logging.WARNING}
    if args.address:
        options["address"] = args.address
    else:
        options.update(num_cpus=os.cpu_count() or 1, object_store_memory=LOCAL_OBJECT_STORE_BYTES)
    ray.init(**options)
    stop_on_sigterm()
    logging.getLogger("ray.tune.execution.tune_controller").addFilter(QuietTrialFailures())
    try:
        trainable = tune.with_resources(run_trial, {"cpu": args.cpus_per_trial})
        path = experiment_path(plan)
        if tune.Tuner.can_restore(str(path)):
            tuner = tune.Tuner.restore(str(path), trainable=trainable, resume_errored=True)
        else:
            tuner = tune.Tuner(
                trainable,
                param_space={
                    "trial": tune.grid_search([t.to_dict() for t in plan.trials]),
                    "sweep_dir": str(plan.sweep_dir),
                    "cwd": os.getcwd(),
                    "report_s": args.report_every,
                },
                tune_config=tune.TuneConfig(
                    reuse_actors=False, trial_name_creator=trial_name, trial_dirname_creator=trial_name
                ),
                run_config=tune.RunConfig(
                    name=EXPERIMENT,
                    storage_path=str(path.parent),
                    failure_config=tune.FailureConfig(max_failures=args.max_failures),
                    checkpoint_config=tune.CheckpointConfig(num_to_keep=None),  # a few tiny files a trial
                    callbacks=[LiveView([t.name for t in plan.trials], args.max_failures, str(plan.sweep_dir))],
                    verbose=0,
                ),
            )
        results = tuner.fit()
        return {r.config["trial"]["name"]: _error_line(r.error) for r in results if r.error is not None and r.config}
    finally:
        ray.shutdown()


def trial_name(trial: Any) -> str:
    """Tune's name and folder of a trial: the sweep's own trial name."""
    return trial.config["trial"]["name"]


def _error_line(error: BaseException) -> str:
    """The line of Tune's error that says why the trial failed (the trainable's own message)."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    ours = [line for line in lines if "TrialFailed:" in line]
    text = ours[-1].split("TrialFailed:", 1)[-1] if ours else (lines[-1] if lines else type(error).__name__)
    return " ".join(text.split())[:400]
