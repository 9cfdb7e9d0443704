"""The paper's Table 1 (success per sub-task) and Table 2 (steps per sub-task) as markdown.

A *row* (one table column, one evaluated agent) is an ``EvalResult.to_dict()``: success rates in
[0, 1], steps in control steps (0.1 s). An *aggregate* row (:func:`aggregate`) has the same keys,
holding the mean across runs, plus ``*_std`` (std across runs) and ``*_n`` (runs that had a value);
its ``"aggregate"`` key is True. The paper's numbers go beside ours for every input mode given.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

Row = dict[str, Any]

PAPER_TABLE1 = {
    "vision": [76.0, 90.8, 82.6, 35.1],
    "vision+proprio": [99.0, 94.9, 92.6, 55.2],
    "overall": {"vision": 20.0, "vision+proprio": 48.0},
}
"""Li & Choe, Table 1: success rate (%) of sub-tasks 1-4 and overall."""

PAPER_TABLE2 = {
    "vision": [(53.0, 113.6), (166.6, 171.3), (245.3, 197.5), (234.1, 129.0)],
    "vision+proprio": [(21.3, 1.5), (32.0, 17.2), (145.5, 138.5), (257.6, 136.4)],
    "overall": {"vision": (2923.2, 2090.1), "vision+proprio": (1488.5, 1176.2)},
}
"""Li & Choe, Table 2: steps (mean, std) of sub-tasks 1-4 and overall."""

PAPER_SUBTASKS = 4


def _missing(x: Any) -> bool:
    return x is None or (isinstance(x, float) and math.isnan(x))


def _pct(x: float | None) -> str:
    return "—" if _missing(x) else f"{100 * x:.1f}%"


def _steps(mean: float | None, std: float | None) -> str:
    return "—" if _missing(mean) else f"{mean:.1f} ± {std:.1f}"


def _at(values: Sequence[Any], i: int) -> Any:
    return values[i] if i < len(values) else None


def _runs_note(n: int | None, total: int) -> str:
    """`` (2/3 runs)`` when only some of the aggregated runs had a value, else empty."""
    return "" if n is None or n >= total else f" ({n}/{total} runs)"


def _success_cell(row: Row, key: str, i: int | None = None) -> str:
    """Success rate of sub-task `i` (``key="subtask_success"``) or overall (``i=None``)."""
    mean = row[key] if i is None else _at(row[key], i)
    if not row.get("aggregate"):
        return _pct(mean)
    if _missing(mean):
        return "—"
    std = row[f"{key}_std"] if i is None else row[f"{key}_std"][i]
    n = row[f"{key}_n"] if i is None else row[f"{key}_n"][i]
    return f"{100 * mean:.1f} ± {100 * std:.1f}%" + _runs_note(n, row["runs"])


def _steps_cell(row: Row, prefix: str, i: int | None = None) -> str:
    """Steps of sub-task `i` (``prefix="subtask_steps"``) or overall (``prefix="overall_steps"``)."""
    mean, std = row[f"{prefix}_mean"], row[f"{prefix}_std"]
    if i is not None:
        mean, std = _at(mean, i), _at(std, i)
    cell = _steps(mean, std)
    if row.get("aggregate") and not _missing(mean):
        n = row[f"{prefix}_n"] if i is None else row[f"{prefix}_n"][i]
        cell += _runs_note(n, row["runs"])
    return cell


def paper_modes(inputs: str | Sequence[str] | None) -> list[str]:
    """The input modes among `inputs` that the paper reports (``vision``, ``vision+proprio``)."""
    modes = [inputs] if isinstance(inputs, str) else list(inputs or [])
    return [m for m in dict.fromkeys(modes) if m in PAPER_TABLE2]


def _depth(rows: dict[str, Row], key: str, modes: list[str]) -> int:
    ours = max((len(r[key]) for r in rows.values()), default=0)
    return max(ours, PAPER_SUBTASKS if modes else 0)


def _markdown(header: list[str], body: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cells) + " |" for cells in body]
    return "\n".join(lines) + "\n"


def table1(rows: dict[str, Row], inputs: str | Sequence[str] | None) -> str:
    """Markdown: success (%) per sub-task and overall; one column per row of `rows`, then one
    ``paper (mode)`` column per input mode of `inputs` that the paper reports."""
    modes = paper_modes(inputs)
    body = []
    for i in range(_depth(rows, "subtask_success", modes)):
        paper = [f"{PAPER_TABLE1[m][i]}%" if i < PAPER_SUBTASKS else "—" for m in modes]
        body.append([str(i + 1), *(_success_cell(r, "subtask_success", i) for r in rows.values()), *paper])
    paper = [f"{PAPER_TABLE1['overall'][m]}%" for m in modes]
    body.append(["**overall**", *(_success_cell(r, "overall_success") for r in rows.values()), *paper])
    if any("greedy_overall_success" in r for r in rows.values()):
        cells = [
            _success_cell(r, "greedy_overall_success") if "greedy_overall_success" in r else "—" for r in rows.values()
        ]
        body.append(["overall, the DDQN's greedy sequence", *cells, *(["—"] * len(modes))])
    return _markdown(["sub-task", *rows, *(f"paper ({m})" for m in modes)], body)


def table2(rows: dict[str, Row], inputs: str | Sequence[str] | None) -> str:
    """Markdown: steps (mean ± std over successful episodes; for aggregates, mean ± std across runs
    of each run's mean) per sub-task and overall, paper beside ours."""
    modes = paper_modes(inputs)
    body = []
    for i in range(_depth(rows, "subtask_steps_mean", modes)):
        paper = [_steps(*PAPER_TABLE2[m][i]) if i < PAPER_SUBTASKS else "—" for m in modes]
        body.append([str(i + 1), *(_steps_cell(r, "subtask_steps", i) for r in rows.values()), *paper])
    paper = [_steps(*PAPER_TABLE2["overall"][m]) for m in modes]
    body.append(["**overall**", *(_steps_cell(r, "overall_steps") for r in rows.values()), *paper])
    return _markdown(["sub-task", *rows, *(f"paper ({m})" for m in modes)], body)


def sequences(rows: dict[str, Row]) -> str:
    """Markdown list of each agent's sub-tasks (the macro-steps behind the numbered table rows)."""
    lines = []
    for name, row in rows.items():
        if row.get("aggregate"):
            text = f"mean ± std across the {row['runs']} runs {', '.join(row['run_names'])}"
            if row["sequences_differ"]:
                text += " (their sequences differ: sub-task *i* is not the same macro-step in every run)"
            elif row["sequence"]:
                text += ": " + "; ".join(f"{i + 1}. {label}" for i, label in enumerate(row["sequence"]))
        elif not row["sequence"]:
            text = "no macro-steps (one policy on the whole task): overall figures only"
        else:
            text = "; ".join(f"{i + 1}. {label}" for i, label in enumerate(row["sequence"]))
        lines.append(f"- **{name}**: {text}")
    return "\n".join(lines) + "\n"


def aggregate_name(inputs: str, runs: int) -> str:
    """Column name of the aggregate of `runs` runs of one input mode."""
    return f"ours, {inputs} ({runs} seeds)"


def _stats(values: Sequence[Any]) -> tuple[float, float, int]:
    """(mean, std, count) of the values that are present; NaN, NaN, 0 if none is."""
    present = [float(v) for v in values if not _missing(v)]
    if not present:
        return float("nan"), float("nan"), 0
    return float(np.mean(present)), float(np.std(present)), len(present)


def _aggregate_list(rows: Sequence[Row], key: str) -> tuple[list[float], list[float], list[int]]:
    depth = max(len(r[key]) for r in rows)
    stats = [_stats([_at(r[key], i) for r in rows]) for i in range(depth)]
    return [s[0] for s in stats], [s[1] for s in stats], [s[2] for s in stats]


def aggregate(names: Sequence[str], rows: Sequence[Row]) -> Row:
    """Mean ± std across runs (e.g. seeds) of each per-run figure of `rows` (named `names`).

    Sub-task *i* is the i-th sub-task of each run's own sequence. Missing values (no episode reached
    a sub-task, no success to count steps of) are left out; ``*_n`` counts the runs that had one.
    """
    if not rows or len(names) != len(rows):
        raise ValueError(f"aggregate needs one name per row and at least one row, got {len(names)} and {len(rows)}")
    out: Row = {"aggregate": True, "runs": len(rows), "run_names": list(names), "episodes": rows[0]["episodes"]}
    seqs = [list(r["sequence"]) for r in rows]
    out["sequences_differ"] = any(s != seqs[0] for s in seqs)
    out["sequence"] = [] if out["sequences_differ"] else seqs[0]
    out["subtask_success"], out["subtask_success_std"], out["subtask_success_n"] = _aggregate_list(
        rows, "subtask_success"
    )
    out["overall_success"], out["overall_success_std"], out["overall_success_n"] = _stats(
        [r["overall_success"] for r in rows]
    )
    if all("greedy_overall_success" in r for r in rows):
        out["greedy_overall_success"], out["greedy_overall_success_std"], out["greedy_overall_success_n"] = _stats(
            [r["greedy_overall_success"] for r in rows]
        )
    # per-run mean steps; their "std" is the spread across runs
    out["subtask_steps_mean"], out["subtask_steps_std"], out["subtask_steps_n"] = _aggregate_list(
        rows, "subtask_steps_mean"
    )
    out["overall_steps_mean"], out["overall_steps_std"], out["overall_steps_n"] = _stats(
        [r["overall_steps_mean"] for r in rows]
    )
    return out
