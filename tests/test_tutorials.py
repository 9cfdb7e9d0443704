"""The tutorials run end to end at the small budget, write pictures, and are jupytext notebooks."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import jupytext
import pytest

TUTORIALS = sorted((Path(__file__).resolve().parents[1] / "tutorials").glob("[0-9][0-9]_*.py"))


def test_there_are_eight_tutorials() -> None:
    assert [p.name[:2] for p in TUTORIALS] == [f"{i:02d}" for i in range(1, 9)]


@pytest.mark.parametrize("path", TUTORIALS, ids=lambda p: p.stem)
def test_tutorial_is_a_percent_notebook(path: Path) -> None:
    notebook = jupytext.read(path)
    kinds = {cell.cell_type for cell in notebook.cells}
    assert {"markdown", "code"} <= kinds
    assert notebook.metadata["jupytext"]["text_representation"]["format_name"] == "percent"


@pytest.mark.parametrize("path", TUTORIALS, ids=lambda p: p.stem)
def test_tutorial_runs_at_small_budget(path: Path, tmp_path: Path) -> None:
    env = {
        **os.environ,
        "FLATLAND_TUTORIAL_BUDGET": "small",
        "FLATLAND_TUTORIAL_OUT": str(tmp_path),
        "SDL_VIDEODRIVER": "dummy",
        "MPLBACKEND": "Agg",
    }
    start = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, str(path)], cwd=path.parents[1], env=env, capture_output=True, text=True, timeout=170
    )
    wall = time.perf_counter() - start
    print(f"{path.name}: {wall:.1f} s")
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert list(tmp_path.rglob("*.png")), f"{path.name} wrote no PNG"
