"""The paper's Table 1 (success per sub-task) and Table 2 (steps per sub-task) as markdown."""

from __future__ import annotations

import math
from typing import Any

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


def _pct(x: float) -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f}%"


def _steps(mean: float, std: float) -> str:
    return "—" if math.isnan(mean) else f"{mean:.1f} ± {std:.1f}"


def table1(rows: dict[str, dict[str, Any]], inputs: str | None) -> str:
    """Markdown: one column per evaluated agent, rows = sub-tasks + overall, paper beside ours."""
    names = list(rows)
    depth = max(len(r["subtask_success"]) for r in rows.values())
    header = "| sub-task | " + " | ".join(names) + (f" | paper ({inputs}) |" if inputs in PAPER_TABLE1 else " |")
    lines = [header, "|" + "---|" * (len(names) + 1 + (inputs in PAPER_TABLE1))]
    for i in range(depth):
        cells = [_pct(r["subtask_success"][i]) if i < len(r["subtask_success"]) else "—" for r in rows.values()]
        paper = PAPER_TABLE1[inputs][i] if inputs in PAPER_TABLE1 and i < 4 else None
        tail = f" | {paper}% |" if inputs in PAPER_TABLE1 else " |"
        lines.append(
            f"| {i + 1} | "
            + " | ".join(cells)
            + (tail if paper is not None else " | — |" if inputs in PAPER_TABLE1 else " |")
        )
    overall = [_pct(r["overall_success"]) for r in rows.values()]
    tail = f" | {PAPER_TABLE1['overall'][inputs]}% |" if inputs in PAPER_TABLE1 else " |"
    lines.append("| **overall** | " + " | ".join(overall) + tail)
    return "\n".join(lines) + "\n"


def table2(rows: dict[str, dict[str, Any]], inputs: str | None) -> str:
    """Markdown: steps (mean ± std over successes) per sub-task and overall."""
    names = list(rows)
    depth = max(len(r["subtask_steps_mean"]) for r in rows.values())
    has_paper = inputs in PAPER_TABLE2
    lines = ["| sub-task | " + " | ".join(names) + (f" | paper ({inputs}) |" if has_paper else " |")]
    lines.append("|" + "---|" * (len(names) + 1 + has_paper))
    for i in range(depth):
        cells = [
            _steps(r["subtask_steps_mean"][i], r["subtask_steps_std"][i]) if i < len(r["subtask_steps_mean"]) else "—"
            for r in rows.values()
        ]
        paper = f" | {_steps(*PAPER_TABLE2[inputs][i])} |" if has_paper and i < 4 else (" | — |" if has_paper else " |")
        lines.append(f"| {i + 1} | " + " | ".join(cells) + paper)
    overall = [_steps(r["overall_steps_mean"], r["overall_steps_std"]) for r in rows.values()]
    tail = f" | {_steps(*PAPER_TABLE2['overall'][inputs])} |" if has_paper else " |"
    lines.append("| **overall** | " + " | ".join(overall) + tail)
    return "\n".join(lines) + "\n"


def sequences(rows: dict[str, dict[str, Any]]) -> str:
    """Markdown list of each agent's sub-tasks (the macro-steps behind the numbered table rows)."""
    lines = []
    for name, row in rows.items():
        steps = "; ".join(f"{i + 1}. {label}" for i, label in enumerate(row["sequence"]))
        lines.append(f"- **{name}**: {steps}")
    return "\n".join(lines) + "\n"
