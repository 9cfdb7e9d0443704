"""``flatland-train``'s argument parser: the flags a user needs; everything else is a config field."""

from __future__ import annotations

import argparse
from pathlib import Path

from flatland_tools.agents.devices import DEVICE_CHOICES
from flatland_tools.cli.common import BACKENDS, INPUTS, PROFILES, fail


def parse_steps(text: str) -> int:
    """``12000000``, ``12M`` or ``500k`` -> env steps; argparse error otherwise."""
    scale = {"k": 1_000, "m": 1_000_000}.get(text[-1:].lower(), 1)
    digits = text[:-1] if scale > 1 else text
    try:
        value = float(digits) * scale
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected env steps such as 12000000, 12M or 500k, got {text!r}") from None
    if not value >= 1 or value > 1e12:
        raise argparse.ArgumentTypeError(f"must be between 1 and 1e12 env steps, got {text!r}")
    return int(value)


def train_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="flatland-train",
        description=(
            "Teach an agent to build a tool and use it, unattended: the hierarchy with state workers "
            "(discovery, then polish and practice along the best way home, chosen on validation "
            "layouts), pixel students distilled from it, and an evaluation on the test layouts. "
            "--resume continues a run from the stage where it stopped. Every other number is a "
            "config field (see flatland_tools/agents/config.py): pass them with --config FILE."
        ),
    )
    p.add_argument("--scene", default=None, help="preset name or .json/.toml scene file (default paper_t_tool)")
    p.add_argument("--backend", choices=BACKENDS, default=None, help="physics engine (default pymunk)")
    p.add_argument(
        "--inputs", choices=INPUTS, default=None, help="the final agent's observations (default vision+proprio)"
    )
    p.add_argument("--profile", choices=PROFILES, default=None, help="budget preset (default quick)")
    p.add_argument(
        "--device",
        choices=DEVICE_CHOICES,
        default=None,
        help="where the networks train: auto (a GPU if torch sees one), cpu or cuda (default auto; resumed: the run's)",
    )
    p.add_argument("--seed", type=int, default=None, help="seed of every generator of the run (default 0)")
    p.add_argument("--out", type=Path, default=None, help="run directory (default runs/<profile>-<inputs>-s<seed>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from where it stopped")
    p.add_argument(
        "--config",
        type=Path,
        default=None,
        help='JSON file of config fields, e.g. {"pipeline": {"polish_rounds": 30}} (with --resume: merged in)',
    )
    p.add_argument(
        "--budget",
        type=parse_steps,
        default=None,
        metavar="STEPS",
        help="env steps the hierarchy's stages may use in all, e.g. 12M (default: the profile's)",
    )
    p.add_argument(
        "--init-from",
        type=Path,
        default=None,
        metavar="RUN_DIR",
        help=(
            "start a new run from RUN_DIR's hierarchy (e.g. on another --backend): its manager, novelty "
            "counts, workers and ways home carried over, everything measured anew"
        ),
    )
    p.add_argument(
        "--baseline",
        choices=("flat",),
        default=None,
        help="train the flat PPO baseline on the whole task instead, with --budget env steps",
    )
    return p


def check_flags(args: argparse.Namespace) -> None:
    """Exit 2 on flag combinations that make no sense, before anything is read or written."""
    if args.seed is not None and args.seed < 0:
        fail(f"--seed must be 0 or more, got {args.seed}")
    if args.init_from is not None and args.resume:
        fail(
            "--init-from starts a new run and --resume continues one; pass one of them "
            "(to continue a fine-tuned run, use --resume --out RUN_DIR)"
        )
    if args.baseline is not None and (args.resume or args.init_from is not None):
        fail("--baseline flat trains in one go: it cannot be combined with --resume or --init-from")
