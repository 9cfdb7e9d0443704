"""The transfer table: zero-shot rows from flatland-eval's tables.json, fine-tuned rows from run
directories (their own env steps and minutes), unfinished or missing seeds as 0% in the mean."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from flatland_tools import runs
from flatland_tools.report.transfer import main, source_rows, transfer_table


def _run(root: Path, name: str, seed: int, success: float | None, subtasks: list[float]) -> Path:
    run_dir = root / name
    run_dir.mkdir()
    (run_dir / runs.CONFIG).write_text(json.dumps({"seed": seed, "inputs": "vision+proprio"}))
    finished = {"polish": {"env_steps": 300_000}, "distill": {"env_steps": 400_000}}
    stage = {"stage": "done" if success is not None else "distill", "finished": finished}
    stage["wall_s"] = {"polish": 1200.0, "distill": 1800.0, "evaluate": 0.0}
    (run_dir / "stage.json").write_text(json.dumps(stage))
    if success is not None:
        (run_dir / "eval.json").write_text(json.dumps({"overall_success": success, "subtask_success": subtasks}))
    return run_dir


def _eval_folder(root: Path) -> Path:
    out = root / "zeroshot"
    out.mkdir()
    columns = {
        "vp-s2 (vision+proprio)": {"overall_success": 0.1, "subtask_success": [0.9, 0.5, float("nan")]},
        "vp-s3 (vision+proprio)": {"overall_success": 0.3, "subtask_success": [1.0, 0.3]},
        "v-s2 (vision)": {"overall_success": 0.0, "subtask_success": [0.0, None]},  # as flatland-eval writes it
        "ours, vision+proprio (2 seeds)": {"overall_success": 0.2},  # an aggregate column: skipped
        "oracle": {"overall_success": 0.96},
    }
    (out / "tables.json").write_text(json.dumps(columns))
    return out


def test_rows_from_both_kinds_of_source(tmp_path: Path) -> None:
    zero = source_rows(_eval_folder(tmp_path))
    tuned = source_rows(_run(tmp_path, "vp-s2", 2, 0.8, [1.0, 0.8])) + source_rows(_run(tmp_path, "vp-s3", 3, None, []))
    lines = transfer_table([("zero-shot", zero), ("fine-tuned", tuned), ("one seed", zero[:1])]).splitlines()
    assert lines[0] == "| condition | inputs | seed 2 | seed 3 | mean ± std | env steps (3D) | minutes (3D) |"
    # (10 + 30) / 2 = 20 ± 10; nothing trained on the target backend
    assert lines[2] == "| zero-shot | vision+proprio | 10% (90/50/—) | 30% (100/30) | 20.0 ± 10.0% | 0.00M | 0 |"
    # the fixture's second fine-tuned run has no eval: counted 0 -> 40 ± 40; env steps 0.4M, 50 minutes each
    # a sub-task that no episode reached reads "—", whether NaN (eval.json) or null (tables.json)
    assert lines[3] == "| zero-shot | vision | 0% (0/—) | — | 0.0 ± 0.0% (1 of 2 seeds) | 0.00M | 0 |"
    assert lines[4] == "| fine-tuned | vision+proprio | 80% (100/80) | not finished | 40.0 ± 40.0% | 0.40M | 50 |"
    # a seed not run at all is left out of the mean, which says so
    assert lines[5] == "| one seed | vision+proprio | 10% (90/50/—) | — | 10.0 ± 0.0% (1 of 2 seeds) | 0.00M | 0 |"


def test_a_source_that_is_neither_kind_is_a_one_line_error(tmp_path: Path) -> None:
    with pytest.raises(SystemExit, match="neither a flatland-train run"):
        main(["--row", "zero-shot", str(tmp_path)])
