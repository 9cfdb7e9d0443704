"""A table of finished pipeline runs, one row per seed, from what each run recorded (its test-layout
``eval.json``, ``summary.json`` and ``stage.json``): success with each input mode, the DDQN's greedy
sequence beside the plan, the teacher's validation, wall-clock per stage and env steps.

    python -m flatland_tools.report.seeds RUN_DIR [RUN_DIR ...] [--out FILE.md]
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from flatland_tools import runs

STATE_STAGES = ("discover", "polish", "practice")


def run_row(run_dir: Path) -> dict[str, Any]:
    """What one finished (or unfinished) run recorded; missing figures are None."""
    config = runs.read_json(run_dir / runs.CONFIG)
    stages = runs.read_json(run_dir / "stage.json")
    evaluation = runs.read_json(run_dir / "eval.json") if (run_dir / "eval.json").is_file() else {}
    finished = stages.get("finished", {})
    wall = stages.get("wall_s", {})
    return {
        "run": run_dir.name,
        "seed": config["seed"],
        "inputs": config["inputs"],
        "stage": stages["stage"],
        "test_success": evaluation.get("overall_success"),
        "greedy_test_success": (evaluation.get("manager_greedy") or {}).get("overall_success"),
        "sequence": evaluation.get("sequence"),
        "way_home_found": finished.get("discover", {}).get("way_home_found"),
        "decisions": finished.get("discover", {}).get("decisions"),
        "discover_env_steps": finished.get("discover", {}).get("env_steps"),
        "teacher_validation": finished.get("practice", {}).get("validation"),
        "polish_validation": finished.get("polish", {}).get("validation"),
        "student_validation": finished.get("distill", {}).get("validation"),
        "state_wall_s": sum(wall.get(s, 0.0) for s in STATE_STAGES),
        "pixel_wall_s": sum(v for s, v in wall.items() if s not in STATE_STAGES),
        "wall_s": sum(wall.values()),
        "env_steps": max((f.get("env_steps") or 0 for f in finished.values()), default=0),
        "hierarchy_env_steps": max((finished.get(s, {}).get("env_steps") or 0 for s in STATE_STAGES), default=0),
        "reused_teacher": any("reused_from" in f for f in finished.values()),
    }


def percent(x: float | None) -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.0f}%"


def mean_std(values: Sequence[float | None]) -> str:
    """``mean ± std`` (population std) over every value; a missing value (a run that did not get
    that far) counts as 0% so that no seed drops out."""
    xs = [0.0 if v is None else float(v) for v in values]
    return f"{100 * np.mean(xs):.1f} ± {100 * np.std(xs):.1f}%" if xs else "—"


def seed_table(rows: Sequence[dict[str, Any]]) -> str:
    """Markdown: one row per seed, a column per input mode, then mean ± std over all seeds."""
    by_seed: dict[int, dict[str, dict[str, Any]]] = {}
    for row in rows:
        by_seed.setdefault(row["seed"], {})[row["inputs"]] = row
    modes = [m for m in ("vision+proprio", "vision", "state") if any(m in r for r in by_seed.values())]
    head = ["seed", *modes, "DDQN greedy (" + modes[0] + ")", "teacher (validation)", "minutes: state + pixel"]
    head += ["env steps (hierarchy)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for seed in sorted(by_seed):
        runs_of = by_seed[seed]
        first = runs_of[modes[0]] if modes[0] in runs_of else next(iter(runs_of.values()))
        cells = [str(seed), *(percent(runs_of[m]["test_success"]) if m in runs_of else "—" for m in modes)]
        cells.append(percent(first["greedy_test_success"]))
        cells.append(percent(first["teacher_validation"]))
        minutes = [f"{first['state_wall_s'] / 60:.0f}"] + [
            f"{runs_of[m]['pixel_wall_s'] / 60:.0f}" for m in modes if m in runs_of
        ]
        cells.append(" + ".join(minutes))
        cells.append(f"{first['hierarchy_env_steps'] / 1e6:.2f}M")  # the students' labelled steps not counted
        lines.append("| " + " | ".join(cells) + " |")
    means = ["**mean ± std**"]
    for mode in modes:
        means.append(mean_std([by_seed[s].get(mode, {}).get("test_success") for s in sorted(by_seed)]))
    means.append(mean_std([by_seed[s].get(modes[0], {}).get("greedy_test_success") for s in sorted(by_seed)]))
    means += ["", "", ""]
    lines.append("| " + " | ".join(means) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m flatland_tools.report.seeds", description=__doc__)
    p.add_argument("run_dirs", nargs="+", type=Path, metavar="RUN_DIR")
    p.add_argument("--out", type=Path, default=None, help="also write the table to this markdown file")
    args = p.parse_args(argv)
    print_table(lambda: seed_table([run_row(d) for d in args.run_dirs]), args.out)


def print_table(build: Callable[[], str], out: Path | None) -> None:
    """Print the markdown table that `build()` makes from run records and, with `out`, write it there
    (atomically); a missing or malformed record exits with a one-line error instead of a traceback."""
    try:
        table = build()
    except (OSError, runs.RunDirError, KeyError, TypeError) as exc:
        raise SystemExit(f"error: {exc}") from None
    print(table)
    if out is not None:
        runs.atomic_write_bytes(out, table.encode())


if __name__ == "__main__":
    main()
