"""flatland-play and flatland-eval: outputs, determinism, clear errors, run dirs untouched."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from flatland_tools.cli import eval_main, play_main, train_main


def _digest(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() for p in folder.rglob("*") if p.is_file()
    }


def test_play_writes_media_and_report(tmp_path: Path) -> None:
    play_main(["--seed", "0", "--out", str(tmp_path)])
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["success"] and [s["sub_task"] for s in report["sub_tasks"]] == [
        "grab crossbar",
        "grab stem",
        "build T",
        "drag target",
    ]
    assert (tmp_path / "episode.gif").stat().st_size > 1000
    assert (tmp_path / "film_strip.png").stat().st_size > 1000


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "smoke"
    train_main(["--profile", "smoke", "--inputs", "state", "--iterations", "2", "--out", str(out), "--no-eval"])
    return out


def test_eval_is_deterministic_and_leaves_the_run_alone(smoke_run: Path, tmp_path: Path) -> None:
    before = _digest(smoke_run)
    eval_main([str(smoke_run), "--episodes", "2", "--out", str(tmp_path / "a")])
    eval_main([str(smoke_run), "--episodes", "2", "--out", str(tmp_path / "b")])
    for name in ("table1.md", "table2.md", "tables.json"):
        assert (tmp_path / "a" / name).read_text() == (tmp_path / "b" / name).read_text()
    assert "scripted oracle" in (tmp_path / "a" / "table1.md").read_text()
    assert "100.0%" in (tmp_path / "a" / "table1.md").read_text()  # the oracle row solves both
    assert (tmp_path / "a" / "fig4_rewards.png").is_file()
    assert list((tmp_path / "a").glob("fig5_*_strip.png")) and list((tmp_path / "a").glob("episode_*.gif"))
    assert _digest(smoke_run) == before


def test_eval_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit):
        eval_main([str(tmp_path / "missing")])
    assert "does not exist" in capsys.readouterr().err
    (tmp_path / "broken" / "checkpoints").mkdir(parents=True)
    (tmp_path / "broken" / "checkpoints" / "last.pt").write_bytes(b"\x00garbage")
    with pytest.raises(SystemExit):
        eval_main([str(tmp_path / "broken")])
    assert "corrupt" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        eval_main([str(tmp_path), "--backend", "mujoco"])
    assert "invalid choice" in capsys.readouterr().err
