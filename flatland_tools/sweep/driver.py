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
    0 all finished, 1 some failed, 2 no Ray or another driver at work, 130 interrupted (re-run the
    same command to resume)."""
    from flatland_tools import runs

    ray = connect(args)
    if ray is None:
        return 2
    lock = runs.RunLock(plan.sweep_dir / "ray")
    try:
        write_plan(plan)
        lock.acquire()
        tune_errors = _fit(plan, args)
    except runs.RunLockedError as exc:
        print(f"error: another flatland-sweep drives this sweep: {exc}", file=sys.stderr)
        return 2
    finally:
        lock.release()
        ray.shutdown()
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


def connect(args: argparse.Namespace) -> Any:
    """Start a local Ray with this machine's cores, or join the cluster at ``--address``; the
    ``ray`` module, or None (with an ``error:`` line) if the cluster cannot be reached."""
    # no usage reports (no network here); Tune's legacy output, which verbose=0 silences: the live
    # view is the sweep's own
    for key, value in (("RAY_USAGE_STATS_ENABLED", "0"), ("RAY_DEDUP_LOGS", "0"), ("RAY_AIR_NEW_OUTPUT", "0")):
        os.environ.setdefault(key, value)
    if args.address and not reachable(args.address):
        print(
            f"error: no Ray cluster answers at --address {args.address} (start one with ray start --head)",
            file=sys.stderr,
        )
        return None
    import ray

    options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "logging_level": logging.WARNING}
    if args.address:
        options["address"] = args.address
    else:
        # "local": a new Ray of our own, even where RAY_ADDRESS or a `ray start` left on this
        # machine would make ray.init join that one
        options.update(address="local", num_cpus=os.cpu_count() or 1, object_store_memory=LOCAL_OBJECT_STORE_BYTES)
    try:
        ray.init(**options)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        text = " ".join(str(exc).split())[:300]
        print(f"error: cannot join the Ray cluster at --address {args.address}: {text}", file=sys.stderr)
        return None
    stop_on_sigterm()
    return ray


def reachable(address: str, timeout_s: float = 5.0) -> bool:
    """Whether ``HOST:PORT`` accepts a TCP connection within `timeout_s` seconds (s); other forms
    (``auto``, ``ray://...``) are left to Ray."""
    import socket

    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit() or "/" in address:
        return True
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            return True
    except OSError:
        return False


def _fit(plan: SweepPlan, args: argparse.Namespace) -> dict[str, str]:
    """Ray Tune over the trials (a new Tuner, or the sweep's own restored); returns trial name ->
    Tune's error for those that failed."""
    from ray import tune

    from flatland_tools.sweep.live import LiveView, QuietTrialFailures
    from flatland_tools.sweep.trial import FlatlandTrial

    logging.getLogger("ray.tune.execution.tune_controller").addFilter(QuietTrialFailures())
    trainable = tune.with_resources(FlatlandTrial, {"cpu": args.cpus_per_trial})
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


def trial_name(trial: Any) -> str:
    """Tune's name and folder of a trial: the sweep's own trial name."""
    return trial.config["trial"]["name"]


def _error_line(error: BaseException) -> str:
    """The line of Tune's error that says why the trial failed (the trainable's own message)."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    ours = [line for line in lines if "TrialFailed:" in line]
    text = ours[-1].split("TrialFailed:", 1)[-1] if ours else (lines[-1] if lines else type(error).__name__)
    return " ".join(text.split())[:400]
