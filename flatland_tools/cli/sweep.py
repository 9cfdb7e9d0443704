"""``flatland-sweep``: every (seed x setting) as one Ray Tune trial that runs the unattended
``flatland-train`` pipeline in its own run directory under ``--out``; one table at the end.

Bad input (seeds, grid keys or values, --config, --out inside a run directory) exits 2 with one
``error:`` line before anything is created; Ray is imported only once the sweep starts.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from flatland_tools.cli.common import BACKENDS, INPUTS, PROFILES
from flatland_tools.cli.train_args import parse_steps


def sweep_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="flatland-sweep",
        description=(
            "Run flatland-train for every seed x setting as Ray Tune trials (local Ray with this machine's "
            "cores by default, a cluster with --address), each in SWEEP_DIR/trials/<trial>. A trial whose "
            "process dies is retried from its run directory; re-running the same command resumes an "
            "interrupted sweep (finished trials are not run again). At the end, flatland-eval over every "
            "trial on the test layouts gives SWEEP_DIR/table.md: one column per trial and mean ± std per "
            "setting over all its seeds, with wall-clock and env steps. TensorBoard: SWEEP_DIR/tensorboard."
        ),
    )
    p.add_argument("--seeds", required=True, help="seeds of every setting: 0-4, 0,3,7 or 0-2,9")
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=V1,V2",
        help="a config field and its values, e.g. pipeline.polish_rounds=20,40 or ppo.learning_rate=1e-3,3e-4; "
        "repeat for more fields (every combination is a setting)",
    )
    p.add_argument("--out", type=Path, required=True, metavar="SWEEP_DIR", help="the sweep's folder")
    p.add_argument(
        "--inputs", choices=INPUTS, default=None, help="final agents' observations (flatland-train's default)"
    )
    p.add_argument("--profile", choices=PROFILES, default="quick", help="budget preset of every trial (default quick)")
    p.add_argument("--backend", choices=BACKENDS, default=None, help="physics engine (flatland-train's default)")
    p.add_argument("--scene", default=None, help="preset name or scene file (flatland-train's default)")
    p.add_argument("--config", type=Path, default=None, help="JSON file of config fields given to every trial")
    p.add_argument("--budget", type=parse_steps, default=None, metavar="STEPS", help="flatland-train --budget")
    p.add_argument(
        "--address",
        default=None,
        metavar="ADDR",
        help="join this Ray cluster (HEAD:6379, or auto) instead of starting Ray here; SWEEP_DIR must then be on "
        "storage that every node sees at the same path",
    )
    p.add_argument("--cpus-per-trial", type=int, default=1, metavar="N", help="CPUs Ray reserves per trial (default 1)")
    p.add_argument(
        "--max-failures",
        type=int,
        default=2,
        metavar="N",
        help="retries of a trial whose process dies, each from its checkpoint (default 2)",
    )
    p.add_argument(
        "--eval-episodes",
        type=int,
        default=None,
        metavar="N",
        help="test layouts of the final table (default: the trials' pipeline.test_episodes)",
    )
    p.add_argument(
        "--report-every", type=float, default=5.0, metavar="S", help="seconds between a trial's progress reports"
    )
    return p


def sweep_main(argv: list[str] | None = None) -> None:
    """``flatland-sweep``: see ``--help``."""
    from flatland_tools.sweep.plan import plan_sweep

    args = sweep_parser().parse_args(argv)
    plan = plan_sweep(args)
    previous = signal.getsignal(signal.SIGTERM)
    try:
        from flatland_tools.sweep.driver import run_sweep, stop_on_sigterm

        stop_on_sigterm()
        code = run_sweep(plan, args)
    except KeyboardInterrupt:
        print(f"interrupted: re-run the same command to resume the sweep in {plan.sweep_dir}", file=sys.stderr)
        code = 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    if code:
        raise SystemExit(code)
