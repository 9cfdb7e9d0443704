"""Tables 1 and 2: per-run columns, mean ± std across seeds, a flat row, the paper beside ours."""

from __future__ import annotations

import math

import pytest

from flatland_tools.report.tables import aggregate, aggregate_name, sequences, table1, table2

NAN = float("nan")


def _row(sub: list[float], overall: float, steps: list[float], total: float, seq: list[str]) -> dict:
    return {
        "sequence": seq,
        "episodes": 10,
        "overall_success": overall,
        "subtask_success": sub,
        "subtask_steps_mean": steps,
        "subtask_steps_std": [1.0] * len(steps),
        "overall_steps_mean": total,
        "overall_steps_std": 2.0,
    }


def test_aggregate_is_mean_and_std_across_runs_skipping_missing_values() -> None:
    a = _row([1.0, 0.5], 0.2, [20.0, 40.0], 100.0, ["x", "y"])
    b = _row([0.5, NAN], 0.0, [30.0, NAN], NAN, ["x", "y"])
    agg = aggregate(["a", "b"], [a, b])
    assert agg["aggregate"] and agg["runs"] == 2 and agg["run_names"] == ["a", "b"]
    assert agg["subtask_success"] == [0.75, 0.5] and agg["subtask_success_std"] == [0.25, 0.0]
    assert agg["subtask_success_n"] == [2, 1]
    assert agg["overall_success"] == pytest.approx(0.1) and agg["overall_success_std"] == pytest.approx(0.1)
    assert agg["subtask_steps_mean"] == [25.0, 40.0] and agg["subtask_steps_std"] == [5.0, 0.0]
    assert agg["overall_steps_mean"] == 100.0 and agg["overall_steps_n"] == 1
    assert agg["sequence"] == ["x", "y"] and not agg["sequences_differ"]
    with pytest.raises(ValueError, match="one name per row"):
        aggregate(["a"], [a, b])


def test_tables_show_aggregate_flat_and_paper_columns() -> None:
    a = _row([1.0, 0.5], 0.2, [20.0, 40.0], 100.0, ["x", "y"])
    b = _row([0.5, NAN], 0.0, [30.0, NAN], NAN, ["x", "z"])
    flat = _row([], 0.0, [], NAN, [])
    name = aggregate_name("vision+proprio", 2)
    assert name == "ours, vision+proprio (2 seeds)"
    rows = {"a": a, "b": b, name: aggregate(["a", "b"], [a, b]), "flat PPO": flat}
    t1 = table1(rows, ["vision+proprio", "vision", "state"])
    header = t1.splitlines()[0]
    assert (
        header
        == "| sub-task | a | b | ours, vision+proprio (2 seeds) | flat PPO | paper (vision+proprio) | paper (vision) |"
    )
    lines = t1.splitlines()
    assert len(lines) == 2 + 4 + 1  # paper's 4 sub-tasks shown even where ours are shorter
    assert lines[2] == "| 1 | 100.0% | 50.0% | 75.0 ± 25.0% | — | 99.0% | 76.0% |"
    assert lines[3] == "| 2 | 50.0% | — | 50.0 ± 0.0% (1/2 runs) | — | 94.9% | 90.8% |"
    assert lines[-1] == "| **overall** | 20.0% | 0.0% | 10.0 ± 10.0% | 0.0% | 48.0% | 20.0% |"
    t2 = table2(rows, "vision+proprio")
    assert "| 1 | 20.0 ± 1.0 | 30.0 ± 1.0 | 25.0 ± 5.0 | — | 21.3 ± 1.5 |" in t2
    assert t2.splitlines()[-1] == "| **overall** | 100.0 ± 2.0 | — | 100.0 ± 0.0 (1/2 runs) | — | 1488.5 ± 1176.2 |"
    listing = sequences(rows)
    assert "their sequences differ" in listing and "no macro-steps" in listing


def test_tables_without_a_paper_mode_have_no_paper_column() -> None:
    rows = {"s": _row([1.0], 1.0, [5.0], 5.0, ["x"])}
    assert "paper" not in table1(rows, "state") and "paper" not in table2(rows, None)
    assert table1(rows, None).splitlines()[-1] == "| **overall** | 100.0% |"
    assert math.isnan(aggregate(["s"], [rows["s"] | {"overall_steps_mean": NAN}])["overall_steps_mean"])
