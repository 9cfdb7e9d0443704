"""The ablation table: one row per arm in a fixed order, a column per seed, unfinished runs as 0%."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from flatland_tools import runs
from flatland_tools.report.ablation import ablation_rows, ablation_table


def _run(root: Path, arm: str, seed: int, success: float | None, found: bool, discover_steps: int) -> None:
    run_dir = root / f"{arm}-s{seed}"
    run_dir.mkdir()
    (run_dir / runs.CONFIG).write_text(json.dumps({"seed": seed, "inputs": "state"}))
    finished = {
        "discover": {"decisions": 9, "env_steps": discover_steps, "way_home_found": found},
        "polish": {"env_steps": 1_500_000, "validation": 0.5},
    }
    stage = {"stage": "done" if success is not None else "polish", "finished": finished}
    stage["wall_s"] = {"discover": 300.0, "polish": 300.0}
    (run_dir / "stage.json").write_text(json.dumps(stage))
    if success is not None:
        evaluation = {"overall_success": success, "manager_greedy": {"overall_success": 0.0}}
        (run_dir / "eval.json").write_text(json.dumps(evaluation))


def test_arms_come_in_order_and_an_unfinished_run_counts_as_zero(tmp_path: Path) -> None:
    _run(tmp_path, "no_masks", 10, 0.2, True, 1_000_000)
    _run(tmp_path, "no_masks", 11, None, False, 1_500_000)
    _run(tmp_path, "base", 10, 0.9, True, 200_000)
    _run(tmp_path, "base", 11, 0.5, True, 600_000)
    (tmp_path / "driver.log").write_text("not a run")
    lines = ablation_table(ablation_rows(tmp_path)).splitlines()
    assert lines[0].startswith("| arm | seed 10 | seed 11 | mean ± std | DDQN greedy | way home found |")
    # base: (90 + 50) / 2 = 70, std 20; discovery 0.2M and 0.6M -> 0.40M; 10 minutes a run
    assert lines[2] == "| `base` | 90% | 50% | 70.0 ± 20.0% | 0.0 ± 0.0% | 2/2 | 0.40M | 1.50M | 10 |"
    # no_masks: the run without a result is shown —, counted 0: (20 + 0) / 2 = 10 ± 10
    assert lines[3] == "| `no_masks` | 20% | — | 10.0 ± 10.0% | 0.0 ± 0.0% | 1/2 | 1.00M | 1.50M | 10 |"


def test_a_folder_without_runs_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(runs.RunDirError, match="no ARM-sSEED run directories"):
        ablation_rows(tmp_path)
