"""The ablation table: one row per arm (every addition on, or one switched off), one column per
seed, from the run directories ``ARM-sSEED`` that ``scripts/ablation.sh`` writes.

    python -m flatland_tools.report.ablation RUNS_DIR [--out FILE.md]

Each cell is the run's own test-layout success (``eval.json``); a run that did not finish counts
as 0% in the means (shown "—"), so that no seed drops out of an arm.
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from flatland_tools import runs
from flatland_tools.report.seeds import mean_std, percent, print_table, run_row

ARMS = ("base", "no_masks", "greedy_plan", "no_tool_approach", "no_progress_bonus")
"""The arms in table order (`configs/ablations/<arm>.json`; ``base`` is the profile itself)."""

_RUN_NAME = re.compile(r"^(?P<arm>.+)-s(?P<seed>\d+)$")


def ablation_rows(runs_dir: Path) -> list[dict[str, Any]]:
    """`run_row` of every ``ARM-sSEED`` run directory under `runs_dir`, with its ``arm`` added."""
    rows = []
    for run_dir in sorted(p for p in runs_dir.iterdir() if p.is_dir()):
        match = _RUN_NAME.match(run_dir.name)
        if match is None or not (run_dir / runs.CONFIG).is_file():
            continue
        rows.append({**run_row(run_dir), "arm": match["arm"]})
    if not rows:
        raise runs.RunDirError(f"no ARM-sSEED run directories in {runs_dir}")
    return rows


def _arm_order(arm: str) -> tuple[int, str]:
    return (ARMS.index(arm) if arm in ARMS else len(ARMS), arm)


def _mean_millions(values: Sequence[float]) -> str:
    return f"{np.mean(values) / 1e6:.2f}M" if values else "—"


def ablation_table(rows: Sequence[dict[str, Any]]) -> str:
    """Markdown: per arm, each seed's test success, mean ± std, the DDQN greedy sequence's mean,
    seeds whose discovery found a way home, discovery's env steps (mean over those), all env steps
    and minutes (means over the arm's runs)."""
    seeds = sorted({r["seed"] for r in rows})
    by_arm: dict[str, dict[int, dict[str, Any]]] = {}
    for row in rows:
        by_arm.setdefault(row["arm"], {})[row["seed"]] = row
    head = ["arm", *(f"seed {s}" for s in seeds), "mean ± std", "DDQN greedy", "way home found"]
    head += ["discovery env steps (found)", "env steps", "minutes"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for arm in sorted(by_arm, key=_arm_order):
        of_seed = by_arm[arm]
        done = list(of_seed.values())
        found = [r for r in done if r["way_home_found"]]
        cells = [f"`{arm}`", *(percent(of_seed[s]["test_success"]) if s in of_seed else "—" for s in seeds)]
        cells.append(mean_std([of_seed.get(s, {}).get("test_success") for s in seeds]))
        cells.append(mean_std([of_seed.get(s, {}).get("greedy_test_success") for s in seeds]))
        cells.append(f"{len(found)}/{len(seeds)}")
        cells.append(_mean_millions([r["discover_env_steps"] for r in found if r["discover_env_steps"]]))
        cells.append(_mean_millions([r["env_steps"] for r in done]))
        cells.append(f"{np.mean([r['state_wall_s'] for r in done]) / 60:.0f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m flatland_tools.report.ablation", description=__doc__)
    p.add_argument("runs_dir", type=Path, metavar="RUNS_DIR")
    p.add_argument("--out", type=Path, default=None, help="also write the table to this markdown file")
    args = p.parse_args(argv)
    print_table(lambda: ablation_table(ablation_rows(args.runs_dir)), args.out)


if __name__ == "__main__":
    main()
