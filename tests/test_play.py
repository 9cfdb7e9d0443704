"""flatland-play: the oracle's GIF, a run's agent and the pretrained one as GIF/MP4, the live window,
one-line errors, and the pretrained-agent file (small, weights only, rebuilt exactly)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from typing import Any

import imageio.v3 as iio
import numpy as np
import pytest
import torch

from flatland_tools import cli
from flatland_tools.cli import play_main, train_main
from flatland_tools.cli.play import _parser
from flatland_tools.pretrained import AGENT, load_pretrained
from flatland_tools.spec.layout_ranges import TEST

ROOT = Path(__file__).resolve().parents[1]
MAX_PRETRAINED_BYTES = 500_000
FIRST = TEST.seed(0)


def _fails(argv: list[str], capsys: pytest.CaptureFixture, *expected: str) -> str:
    """`play_main(argv)` exits 2 with one ``error:`` line holding every `expected` text; returns it."""
    with pytest.raises(SystemExit) as exc:
        play_main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    for text in expected:
        assert text in err, err
    return err


def _make_pretrained_main() -> Any:
    spec = importlib.util.spec_from_file_location("make_pretrained", ROOT / "scripts" / "make_pretrained.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.main


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished smoke pipeline run with state inputs (two decisions, a few seconds)."""
    root = tmp_path_factory.mktemp("play")
    config = root / "two-decisions.json"
    config.write_text(json.dumps({"iterations": 2}))
    out = root / "smoke-state"
    train_main(["--profile", "smoke", "--inputs", "state", "--config", str(config), "--out", str(out)])
    return out


def _eval_episodes(run: Path, n: int) -> list[tuple[int, bool, int]]:
    """(seed, success, steps) of the first `n` test episodes of the run's own evaluation."""
    rows = json.loads((run / "eval.json").read_text())["per_episode"][:n]
    return [(r["seed"], r["success"], r["steps"]) for r in rows]


def _played(out: Path) -> list[tuple[int, bool, int]]:
    rows = json.loads((out / "report.json").read_text())["episodes"]
    return [(r["seed"], r["success"], r["steps"]) for r in rows]


def test_every_flag_has_help() -> None:
    actions = [a for a in _parser()._actions if a.dest != "help"]
    assert {a.dest for a in actions} >= {"agent", "backend", "camera", "render", "episodes", "seed", "out", "scene"}
    assert all(a.help for a in actions), [a.dest for a in actions if not a.help]


def test_oracle_gif_keeps_its_outputs(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    play_main(["--seed", "0", "--out", str(tmp_path)])
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["success"] and len(report["sub_tasks"]) == 4
    assert (tmp_path / "episode.gif").stat().st_size > 1000
    assert (tmp_path / "film_strip.png").stat().st_size > 1000
    out = capsys.readouterr().out
    assert "episode 0 (layout 0): success in" in out and "scripted oracle: 1/1 episodes succeeded" in out


def test_agent_run_writes_gifs_and_mp4s(smoke_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    gifs, mp4s = tmp_path / "gif", tmp_path / "mp4"
    play_main(["--agent", str(smoke_run), "--episodes", "2", "--out", str(gifs)])
    play_main(["--agent", str(smoke_run), "--episodes", "2", "--render", "mp4", "--out", str(mp4s)])
    out = capsys.readouterr().out
    steps = [e["steps"] for e in json.loads((mp4s / "report.json").read_text())["episodes"]]
    for i in range(2):
        assert f"episode {i} (layout {FIRST + i}): " in out
        assert iio.imread(gifs / f"episode_{i}.gif").ndim == 4  # a still arm makes a one-frame GIF
        video = iio.imread(mp4s / f"episode_{i}.mp4", plugin="FFMPEG")
        assert video.shape[0] == steps[i] + 1  # the layout, then every control step
    assert out.count("smoke-state: 0/2") + out.count("smoke-state: 1/2") + out.count("smoke-state: 2/2") == 2
    assert (gifs / "film_strip.png").is_file() and (mp4s / "film_strip.png").is_file()
    # the same episodes as the run's own evaluation on the test layouts (greedy workers repeat exactly)
    assert _played(gifs) == _played(mp4s) == _eval_episodes(smoke_run, 2)


def test_agent_on_pybullet_native_camera(smoke_run: Path, tmp_path: Path) -> None:
    flags = ["--backend", "pybullet", "--camera", "native", "--render", "mp4", "--out", str(tmp_path)]
    play_main(["--agent", str(smoke_run), *flags])
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["backend"] == "pybullet" and report["camera"] == "native"
    assert iio.imread(tmp_path / "episode_0.mp4", plugin="FFMPEG").shape[0] > 1


def test_shipped_pretrained_agent_plays(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert AGENT.is_file() and AGENT.stat().st_size < MAX_PRETRAINED_BYTES
    state = torch.load(AGENT, weights_only=True)
    assert state["format"] == "flatland_tools.pretrained/1" and state["sequence"]
    play_main(["--agent", "pretrained", "--out", str(tmp_path)])
    assert (tmp_path / "episode_0.gif").is_file()
    assert "pretrained: " in capsys.readouterr().out


def _keys(tree: Any) -> set[str]:
    if isinstance(tree, dict):
        return {str(k) for k in tree} | {k for v in tree.values() for k in _keys(v)}
    return set()


def test_make_pretrained_from_smoke_run(smoke_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from flatland_tools.agents.hierarchy.checkpoint import load_trainer
    from flatland_tools.runs import load_checkpoint

    small, exact = tmp_path / "agent16.pt", tmp_path / "agent32.pt"
    make = _make_pretrained_main()
    make([str(smoke_run), "--out", str(small)])
    make([str(smoke_run), "--out", str(exact), "--dtype", "float32"])
    assert "KiB, float16" in capsys.readouterr().out
    assert small.stat().st_size < MAX_PRETRAINED_BYTES and small.stat().st_size < exact.stat().st_size
    state = torch.load(small, weights_only=True)
    assert not _keys(state) & {"optimizer", "replay", "pools", "plan_pools", "q_target", "rng", "torch_rng"}
    run = load_trainer(load_checkpoint(smoke_run))
    played = load_pretrained(exact)
    assert [m.label for m in played.sequence()] == [m.label for m in run.sequence()] == state["sequence"]
    for key, weights in state["workers"].items():
        ours = played.workers[key].net.state_dict()
        theirs = run.workers[key].net.state_dict()
        assert all(torch.equal(ours[name], theirs[name]) for name in weights)
    out = tmp_path / "play"
    play_main(["--agent", str(exact), "--episodes", "2", "--out", str(out)])
    assert _played(out) == _eval_episodes(smoke_run, 2)


def test_make_pretrained_refuses_a_missing_run(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as exc:
        _make_pretrained_main()([str(tmp_path / "nope"), "--out", str(tmp_path / "a.pt")])
    assert exc.value.code == 2 and "does not exist" in capsys.readouterr().err


def test_human_without_display_fails_in_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(cli, "USER_SDL_VIDEODRIVER", None, raising=False)  # as if the user set no driver
    _fails(["--render", "human"], capsys, "--render human needs a display", "--render gif", "--render mp4")
    _fails(["--render", "human", "--backend", "pybullet"], capsys, "DISPLAY and WAYLAND_DISPLAY are unset")
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(cli, "USER_SDL_VIDEODRIVER", "dummy", raising=False)
    _fails(["--render", "human"], capsys, "SDL_VIDEODRIVER=dummy", "--render gif")


def test_human_window_shows_the_agent(
    smoke_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    """The live pygame window, on SDL's offscreen driver (no screen needed), at a fast frame rate."""
    from flatland_tools.envs.tool_env import FlatlandEnv

    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # restored after the test
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(cli, "USER_SDL_VIDEODRIVER", "offscreen", raising=False)
    monkeypatch.setitem(FlatlandEnv.metadata, "render_fps", 10_000)
    monkeypatch.chdir(tmp_path)
    play_main(["--agent", str(smoke_run), "--render", "human"])
    assert f"episode 0 (layout {FIRST}): " in capsys.readouterr().out
    assert not list(tmp_path.iterdir())  # watching writes nothing


def test_gui_camera_sees_the_whole_arena() -> None:
    """The PyBullet GUI's camera: every arena corner projects inside its window (4:3, 90 degrees of
    vertical view, as ``getDebugVisualizerCamera`` reports under Xvfb)."""
    import pybullet as p

    from flatland_tools.backends.pybullet.backend import gui_camera
    from flatland_tools.spec import resolve_scene

    spec = resolve_scene("paper_t_tool")
    cam = gui_camera(spec)
    view = p.computeViewMatrixFromYawPitchRoll(
        cam["cameraTargetPosition"], cam["cameraDistance"], cam["cameraYaw"], cam["cameraPitch"], 0.0, 2
    )
    projection = p.computeProjectionMatrixFOV(90.0, 4 / 3, 0.01, 10.0)
    matrix = np.reshape(projection, (4, 4)).T @ np.reshape(view, (4, 4)).T  # pybullet's are column-major
    w, h = spec.arena.width, spec.arena.height
    corners = np.array([[x, y, 0.0, 1.0] for x in (0.0, w) for y in (0.0, h)])
    clip = corners @ matrix.T
    ndc = clip[:, :2] / clip[:, 3:]
    assert np.all(np.abs(ndc) < 1.0), ndc
    assert np.ptp(ndc[:, 0]) > 1.0  # and fills more than half the window's width


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--episodes", "0"], "--episodes must be at least 1"),
        (["--camera", "native"], "--camera native needs --backend pybullet"),
        (["--agent", "pretrained", "--scene", "single_stick"], "--scene is for the oracle"),
        (["--scene", "no_such_scene"], "no_such_scene"),
    ],
)
def test_bad_flags_fail_in_one_line(argv: list[str], expected: str, capsys: pytest.CaptureFixture) -> None:
    _fails(argv, capsys, expected)


def test_bad_agents_fail_in_one_line(tmp_path: Path, smoke_run: Path, capsys: pytest.CaptureFixture) -> None:
    _fails(["--agent", str(tmp_path / "missing")], capsys, "--agent", "does not exist")
    corrupt = tmp_path / "corrupt"
    (corrupt / "checkpoints").mkdir(parents=True)
    (corrupt / "checkpoints" / "last.pt").write_bytes(b"not a checkpoint")
    _fails(["--agent", str(corrupt)], capsys, "--agent", "corrupt")
    (tmp_path / "bad.pt").write_bytes(np.arange(10).tobytes())
    _fails(["--agent", str(tmp_path / "bad.pt")], capsys, "--agent", "not a pretrained-agent file")
    _fails(["--agent", str(smoke_run), "--out", str(smoke_run / "media")], capsys, "inside run directory")
