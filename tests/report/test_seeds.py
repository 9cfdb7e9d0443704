"""The per-seed table of pipeline runs: every seed in, missing results counted as failures."""

from __future__ import annotations

from flatland_tools.report.seeds import seed_table


def _row(seed: int, inputs: str, success: float | None, greedy: float | None = 0.0) -> dict:
    return {
        "seed": seed,
        "inputs": inputs,
        "test_success": success,
        "greedy_test_success": greedy,
        "teacher_validation": 0.9,
        "state_wall_s": 600.0,
        "pixel_wall_s": 1200.0,
        "env_steps": 2_600_000,
        "hierarchy_env_steps": 2_500_000,
    }


def test_the_table_has_every_seed_and_counts_a_missing_result_as_zero() -> None:
    rows = [
        _row(0, "vision+proprio", 0.9),
        _row(1, "vision+proprio", 0.7),
        _row(0, "vision", 0.8),
        _row(1, "vision", None),
    ]
    lines = seed_table(rows).splitlines()
    assert lines[0].startswith("| seed | vision+proprio | vision |")
    assert lines[2].startswith("| 0 | 90% | 80% | 0% | 90% | 10 + 20 + 20 | 2.50M |")
    assert lines[3].startswith("| 1 | 70% | — |")
    assert lines[4].startswith("| **mean ± std** | 80.0 ± 10.0% | 40.0 ± 40.0% | 0.0 ± 0.0% |")
