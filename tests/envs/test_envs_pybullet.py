"""Every environment runs unchanged on PyBullet; the oracle plan works there; same schematic image."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import flatland_tools.envs as fenvs
from flatland_tools.envs import ManagerEnv, ToolEnv
from flatland_tools.oracle import t_tool_plan
from flatland_tools.render import SchematicRenderer

pytestmark = pytest.mark.filterwarnings("ignore:.*Box observation space (minimum|maximum).*")


@pytest.mark.parametrize("env_id", fenvs.ENV_IDS)
def test_check_env_pybullet(env_id: str) -> None:
    env = gym.make(env_id, backend="pybullet")
    check_env(env.unwrapped)
    env.close()


def test_native_camera_observation() -> None:
    env = ToolEnv(backend="pybullet", camera="native")
    obs, _ = env.reset(seed=0)
    assert obs["image"].shape == (84, 84, 3) and obs["image"].dtype == np.uint8
    red = (obs["image"][..., 0] > 180) & (obs["image"][..., 1] < 80) & (obs["image"][..., 2] < 80)
    assert red.sum() > 3  # the target is visible
    env.close()


def test_same_schematic_image_on_both_backends() -> None:
    a, b = ToolEnv(backend="pymunk"), ToolEnv(backend="pybullet")
    a.reset(seed=3)
    b.reset(seed=3)
    b.world.set_state(a.world.get_state())
    renderer = SchematicRenderer(a.spec_scene, 84, 84)
    np.testing.assert_allclose(b.world.body_poses(), a.world.body_poses(), atol=1e-6)
    image_a, image_b = renderer.render(a.world.body_poses()), renderer.render(b.world.body_poses())
    assert np.mean(image_a != image_b) < 0.002  # at most a few edge pixels differ by rounding


def test_oracle_plan_through_manager_env_on_pybullet() -> None:
    env = ManagerEnv(backend="pybullet", inputs="state")
    env.reset(seed=1)
    index = {m: i for i, m in enumerate(env.macro_steps)}
    for macro in t_tool_plan(env.spec_scene):
        _, reward, terminated, _, info = env.step(index[macro])
        assert info["macro_success"], macro.label
    assert terminated and reward == 1.0
    env.close()
