"""The transfer table of docs/transfer.md: one row per condition (zero-shot, fine-tuned, ...) and
input mode, one column per seed, each cell the overall test success with the sub-task successes
in plan order, then the mean ± std and what the condition cost on the target backend.

    python -m flatland_tools.report.transfer --row LABEL SOURCE [SOURCE ...] [--row ...] [--out FILE.md]

A SOURCE is either a ``flatland-train`` run directory (its own ``eval.json`` on the test layouts;
its env steps and wall-clock, all stages, from ``stage.json``) or a ``flatland-eval --out`` folder
(every per-run column of its ``tables.json``, named ``NAME-sSEED (INPUTS)``; nothing trained, so 0
env steps and 0 minutes). A run that did not finish counts as 0% in the mean; a seed not run at
all (shown "—") is left out of it, and the mean says how many seeds it covers.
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

_EVAL_COLUMN = re.compile(r"^\S+-s(?P<seed>\d+) \((?P<inputs>[a-z+]+)\)$")


def _result(evaluation: dict[str, Any]) -> dict[str, Any]:
    return {"success": evaluation["overall_success"], "subtasks": list(evaluation.get("subtask_success", []))}


def source_rows(source: Path) -> list[dict[str, Any]]:
    """(seed, inputs, success, sub-task successes, env steps, wall_s) of each agent in `source`."""
    if (source / runs.CONFIG).is_file() and (source / "stage.json").is_file():
        row = run_row(source)
        evaluation = runs.read_json(source / "eval.json") if (source / "eval.json").is_file() else None
        result = _result(evaluation) if evaluation else {"success": None, "subtasks": []}
        return [
            {
                "seed": row["seed"],
                "inputs": row["inputs"],
                **result,
                "env_steps": row["env_steps"],
                "wall_s": row["wall_s"],
                "finished": row["stage"] == "done",
            }
        ]
    if (source / "tables.json").is_file():
        columns = runs.read_json(source / "tables.json")
        found = []
        for name, column in columns.items():
            match = _EVAL_COLUMN.match(name)
            if match and "overall_success" in column:
                found.append(
                    {
                        "seed": int(match["seed"]),
                        "inputs": match["inputs"],
                        **_result(column),
                        "env_steps": 0,
                        "wall_s": 0.0,
                        "finished": True,
                    }
                )
        if not found:
            raise runs.RunDirError(f"{source / 'tables.json'} has no per-run columns named NAME-sSEED (INPUTS)")
        return found
    raise runs.RunDirError(
        f"{source} is neither a flatland-train run (config.json, stage.json) nor a flatland-eval folder (tables.json)"
    )


def _cell(agent: dict[str, Any] | None) -> str:
    if agent is None or agent["success"] is None:
        return "—" if agent is None or agent["finished"] else "not finished"
    # a sub-task no episode reached: NaN in a run's eval.json, null in flatland-eval's tables.json
    parts = "/".join("—" if x is None or np.isnan(x) else f"{100 * x:.0f}" for x in agent["subtasks"])
    return f"{percent(agent['success'])} ({parts})" if parts else percent(agent["success"])


def transfer_table(rows: Sequence[tuple[str, Sequence[dict[str, Any]]]]) -> str:
    """Markdown: per (label, inputs), each seed's ``overall (sub-task %s)``, mean ± std over the
    seeds it has (unfinished runs as 0%), and the mean env steps and minutes of its finished runs on
    the target backend."""
    seeds = sorted({a["seed"] for _, agents in rows for a in agents})
    head = ["condition", "inputs", *(f"seed {s}" for s in seeds), "mean ± std", "env steps (3D)", "minutes (3D)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, agents in rows:
        for inputs in dict.fromkeys(a["inputs"] for a in agents):
            of_seed = {a["seed"]: a for a in agents if a["inputs"] == inputs}
            cells = [label, inputs, *(_cell(of_seed.get(s)) for s in seeds)]
            cells.append(mean_std([a["success"] for a in of_seed.values()]))
            if len(of_seed) < len(seeds):
                cells[-1] += f" ({len(of_seed)} of {len(seeds)} seeds)"
            costs = [a for a in of_seed.values() if a["finished"]] or list(of_seed.values())
            cells.append(f"{np.mean([a['env_steps'] for a in costs]) / 1e6:.2f}M")
            cells.append(f"{np.mean([a['wall_s'] for a in costs]) / 60:.0f}")
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m flatland_tools.report.transfer", description=__doc__)
    p.add_argument(
        "--row",
        nargs="+",
        action="append",
        required=True,
        metavar=("LABEL", "SOURCE"),
        help="a row's label, then its run directories or flatland-eval folders",
    )
    p.add_argument("--out", type=Path, default=None, help="also write the table to this markdown file")
    args = p.parse_args(argv)
    for row in args.row:
        if len(row) < 2:
            p.error(f"--row {row[0]!r} names no SOURCE: give a run directory or flatland-eval folder after the label")

    def build() -> str:
        return transfer_table(
            [(label, [a for s in sources for a in source_rows(Path(s))]) for label, *sources in args.row]
        )

    print_table(build, args.out)


if __name__ == "__main__":
    main()
