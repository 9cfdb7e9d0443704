"""``flatland-play`` (the scripted oracle's T plan, filmed) and ``flatland-eval`` (in `flatland_tools.report`)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from flatland_tools.cli.common import BACKENDS, fail


def play_main(argv: list[str] | None = None) -> None:
    """``flatland-play``: run the scripted oracle's T plan once and write a GIF, a film strip and a report."""
    p = argparse.ArgumentParser(prog="flatland-play", description=play_main.__doc__)
    p.add_argument("--backend", choices=BACKENDS, default="pymunk")
    p.add_argument("--scene", default="paper_t_tool")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("runs/oracle-demo"))
    args = p.parse_args(argv)
    from flatland_tools.demo import oracle_demo

    try:
        summary = oracle_demo(args.scene, args.backend, args.seed, args.out)
    except (ValueError, ModuleNotFoundError) as exc:
        fail(str(exc))
    print(json.dumps(summary, indent=2))


def eval_main(argv: list[str] | None = None) -> None:
    """``flatland-eval``: evaluate run directories (see ``--help``)."""
    from flatland_tools.report.evaluate_cli import main

    main(argv)
