"""The camera a run's pixel workers were trained on: recorded in its config, used by its workers and
evaluations, checked by flatland-eval, and what films its evaluation media."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from flatland_tools.agents.config import HRLConfig
from flatland_tools.agents.hierarchy.workers import make_subtask_env
from flatland_tools.cli import eval_main, train_main
from flatland_tools.envs import ManagerEnv
from flatland_tools.report.evaluate_cli import LoadedRun, _camera
from flatland_tools.spec import resolve_scene
from flatland_tools.spec.layout_ranges import TEST


def test_auto_camera_is_the_backends_own() -> None:
    assert HRLConfig().camera == "auto"
    assert HRLConfig(backend="pymunk").image_camera() == "schematic"
    assert HRLConfig(backend="pybullet").image_camera() == "native"
    assert HRLConfig(backend="pybullet", camera="schematic").image_camera() == "schematic"


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"camera": "native"}, "config field 'camera' is 'native', which needs backend 'pybullet'"),
        ({"camera": "fisheye"}, "config field 'camera' must be one of ['auto', 'schematic', 'native']"),
        ({"camera": 3}, "config field 'camera' must be a string"),
    ],
)
def test_bad_camera_is_refused(fields: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        HRLConfig.from_dict(fields)


def test_workers_see_the_configured_camera() -> None:
    config = HRLConfig(backend="pybullet", inputs="vision")
    env = make_subtask_env(config, "right.hand -> crossbar.0", None)
    try:
        assert env.unwrapped.observer.camera == "native"
        obs, _ = env.reset(seed=0)
        native = env.unwrapped.world.backend.render_native(84, 84)
        assert np.array_equal(obs["image"][-1], native)  # the newest stacked frame is PyBullet's own
    finally:
        env.close()


def _pick(config: HRLConfig, backend: str | None = None, camera: str | None = None, transfer: bool = False) -> str:
    args = argparse.Namespace(backend=backend, camera=camera, transfer=transfer)
    return _camera(LoadedRun(Path("runs/r"), "r", config), args)


def _refused(capsys: pytest.CaptureFixture, config: HRLConfig, expected: str, **flags: object) -> None:
    with pytest.raises(SystemExit) as exc:
        _pick(config, **flags)  # type: ignore[arg-type]
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.startswith("error: ") and expected in err, err


def test_eval_uses_the_trained_camera(capsys: pytest.CaptureFixture) -> None:
    flat_2d, flat_3d = HRLConfig(backend="pymunk"), HRLConfig(backend="pybullet")
    assert _pick(flat_2d) == "schematic"
    assert _pick(flat_3d) == "native"
    assert _pick(flat_2d, backend="pybullet") == "schematic"  # zero-shot 3D, same camera
    assert _pick(flat_2d, backend="pybullet", camera="native", transfer=True) == "native"
    assert _pick(HRLConfig(inputs="state"), backend="pybullet", camera="native") == "native"  # no images
    _refused(
        capsys,
        flat_2d,
        "trained on the schematic camera, not native: add --transfer",
        backend="pybullet",
        camera="native",
    )
    _refused(capsys, flat_3d, "trained on the native camera, not schematic: add --transfer", camera="schematic")
    _refused(capsys, flat_3d, "native camera, which pymunk lacks", backend="pymunk")
    _refused(capsys, flat_2d, "--camera native needs the pybullet backend", camera="native", transfer=True)


def test_pybullet_eval_media_come_from_pybullets_camera(tmp_path: Path) -> None:
    config = tmp_path / "two-decisions.json"
    config.write_text(json.dumps({"iterations": 2}))
    run, out = tmp_path / "smoke", tmp_path / "eval"
    train_main(["--profile", "smoke", "--inputs", "state", "--config", str(config), "--out", str(run)])
    flags = ["--backend", "pybullet", "--camera", "native", "--episodes", "1", "--no-baselines"]
    eval_main([str(run), *flags, "--out", str(out)])
    strip = next(out.glob("fig5_*_strip.png"))  # its first tile: the first test layout at reset
    spec = resolve_scene("paper_t_tool")
    env = ManagerEnv(backend="pybullet", inputs="state")
    try:
        env.reset(seed=TEST.seed(0))
        first = env.world.backend.render_native(spec.render.width, spec.render.height)
    finally:
        env.close()
    tile = iio.imread(strip)[: first.shape[0], : first.shape[1], :3]
    assert np.array_equal(tile, first)
