"""``flatland-train``'s argument parser and the checks of flag combinations."""

from __future__ import annotations

import argparse
from pathlib import Path

from flatland_tools.cli.common import BACKENDS, INPUTS, PROFILES, fail


def train_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="flatland-train",
        description=(
            "Train the hierarchical agent (DDQN manager + PPO workers) and write a run directory. "
            "--resume continues the run in --out; --init-from RUN_DIR starts a new run (fine-tuning, "
            "e.g. on another --backend) from RUN_DIR's manager, novelty counts and worker networks."
        ),
    )
    src = "; with --init-from: the source run's"
    p.add_argument("--backend", choices=BACKENDS, default=None, help=f"physics engine (default pymunk{src})")
    p.add_argument("--inputs", choices=INPUTS, default=None, help=f"worker observations (default vision+proprio{src})")
    p.add_argument("--profile", choices=PROFILES, default=None, help="budget preset (default quick)")
    p.add_argument("--scene", default=None, help=f"preset name or .json/.toml scene file (default paper_t_tool{src})")
    p.add_argument("--seed", type=int, default=None, help="default 0 (with --init-from: the source run's)")
    p.add_argument("--out", type=Path, default=None, help="run directory (default runs/<profile>-<inputs>-s<seed>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument(
        "--init-from",
        type=Path,
        default=None,
        metavar="RUN_DIR",
        help=(
            "start a new run from RUN_DIR's checkpoint: its config with this command's --backend, "
            "--profile, --config, --seed and --iterations applied; manager (epsilon stays decayed), "
            "novelty counts and worker networks carried over; start states, edges and competence "
            "re-measured. --scene/--inputs, if given, must match RUN_DIR's (default --out "
            "runs/<RUN_DIR name>-ft-<backend>)"
        ),
    )
    p.add_argument(
        "--distill-from",
        type=Path,
        default=None,
        metavar="RUN_DIR",
        help=(
            "start a new pixel run (--inputs vision+proprio or vision) from RUN_DIR, a run trained with "
            "--inputs state: its manager is carried over and each worker of its sequence is "
            "distilled into the paper's pixel network by DAgger (see agents/distill.py); with "
            "--init-from PIXEL_RUN (an earlier distilled run), its workers are the starting students "
            "and DAgger goes on from them"
        ),
    )
    p.add_argument("--distill-rounds", type=int, default=5, help="DAgger rounds per worker (with --distill-from)")
    p.add_argument(
        "--distill-steps", type=int, default=2048, help="env steps labelled per DAgger round (with --distill-from)"
    )
    p.add_argument(
        "--distill-buffer",
        type=int,
        default=24_000,
        metavar="SAMPLES",
        help=(
            "with --distill-from: labelled samples kept per macro-step, oldest dropped first "
            "(about 85 KB each for 4 stacked 84x84 frames, so 24,000 take about 2 GB per process)"
        ),
    )
    p.add_argument(
        "--distill-final-epochs",
        type=int,
        default=0,
        metavar="EPOCHS",
        help=(
            "with --distill-from: passes over all labelled data after the last DAgger round, the learning "
            "rate falling linearly to 0 over them"
        ),
    )
    p.add_argument(
        "--distill-processes",
        type=int,
        default=1,
        help="macro-steps distilled at once, one process each (with --distill-from; 2 uses both cores here)",
    )
    p.add_argument(
        "--distill-own-starts",
        type=int,
        default=0,
        metavar="EPISODES",
        help=(
            "with --distill-from and --init-from: run the earlier students' sequence on EPISODES fresh layouts and "
            "add the states they reach at each node to the teacher's start states there"
        ),
    )
    p.add_argument(
        "--config",
        type=Path,
        default=None,
        help="JSON file of HRLConfig overrides (with --resume: merged into the run's)",
    )
    p.add_argument("--iterations", type=int, default=None, help="manager decisions (overrides the profile)")
    p.add_argument("--checkpoint-every", type=int, default=1, help="manager decisions between checkpoints")
    p.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest on 2 shared cores)")
    p.add_argument("--no-eval", action="store_true", help="skip the evaluation at the end")
    p.add_argument(
        "--stop-at-goal",
        action="store_true",
        help="end the manager's decisions at the first one that brings the target home (then --polish, if given)",
    )
    p.add_argument(
        "--polish",
        type=int,
        default=0,
        metavar="ROUNDS",
        help=(
            "after the decisions, follow the plan through the discovered transitions ROUNDS times, "
            "training the workers that fail along it (forced decisions, logged like the others)"
        ),
    )
    p.add_argument(
        "--baseline",
        choices=("flat",),
        default=None,
        help="train the flat PPO baseline on the whole task instead, with the profile's env-step budget",
    )
    return p


def check_flags(args: argparse.Namespace) -> None:
    """Exit 2 on flag combinations that make no sense, before anything is read or written."""
    if args.distill_from is not None and (args.resume or args.baseline is not None):
        fail("--distill-from starts a new run; it cannot be combined with --resume or --baseline")
    if args.init_from is not None and args.resume:
        fail(
            "--init-from starts a new run and --resume continues one; pass one of them "
            "(to continue a fine-tuned run, use --resume --out RUN_DIR)"
        )
    if args.init_from is not None and args.baseline is not None:
        fail("--init-from starts from a hierarchical run; it cannot be combined with --baseline")
    if args.distill_from is not None and args.inputs == "state":
        fail("--distill-from distils into pixel workers: pass --inputs vision+proprio or --inputs vision")
    if args.distill_own_starts and args.init_from is None:
        fail("--distill-own-starts runs an earlier distilled run's workers: pass it with --init-from PIXEL_RUN")
    if (
        args.distill_rounds < 1
        or args.distill_steps < 8
        or args.distill_processes < 1
        or args.distill_own_starts < 0
        or args.distill_final_epochs < 0
        or args.distill_buffer < 1
    ):
        fail(
            "--distill-rounds, --distill-processes and --distill-buffer must be at least 1, --distill-steps at "
            "least 8, and --distill-own-starts and --distill-final-epochs at least 0"
        )
