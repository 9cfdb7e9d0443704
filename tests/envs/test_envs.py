"""Environments: gymnasium contract, observations, rewards, bad input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env

import flatland_tools.envs as fenvs
from flatland_tools.envs import FrameStackImage, SubtaskEnv, ToolEnv
from flatland_tools.macro_steps import MacroStep
from flatland_tools.spec import SpecError

pytestmark = pytest.mark.filterwarnings("ignore:.*Box observation space (minimum|maximum).*")


@pytest.mark.parametrize("env_id", fenvs.ENV_IDS)
def test_check_env_every_registered_id(env_id: str) -> None:
    env = gym.make(env_id)
    check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("inputs", ["vision", "vision+proprio", "state"])
def test_check_env_input_modes(inputs: str) -> None:
    env = ToolEnv(inputs=inputs, render_mode="rgb_array")
    check_env(env)
    obs, _ = env.reset(seed=0)
    if inputs == "state":
        assert set(obs) == {"state"}
    else:
        assert obs["image"].shape == (84, 84, 3) and obs["image"].dtype == np.uint8
        assert ("proprio" in obs) == (inputs == "vision+proprio")
    assert env.render().shape == (env.spec_scene.render.height, env.spec_scene.render.width, 3)


def test_make_accepts_backend_and_scene_kwargs(tmp_path) -> None:
    from flatland_tools.spec import save, single_stick

    path = save(single_stick(), tmp_path / "stick.toml")
    env = gym.make("flatland_tools/ToolEnv-v0", backend="pymunk", scene=str(path))
    assert env.action_space.shape == (3,)
    env = gym.make("flatland_tools/ToolEnv-v0", scene="single_stick")
    assert env.observation_space["proprio"].shape == (6,)


def test_bad_arguments_named() -> None:
    with pytest.raises(ValueError, match="valid backends"):
        ToolEnv(backend="mujoco")
    with pytest.raises(SpecError, match="preset name"):
        ToolEnv(scene="no_such_scene")
    with pytest.raises(ValueError, match="unknown inputs 'pixels'"):
        ToolEnv(inputs="pixels")
    with pytest.raises(ValueError, match="render_mode"):
        ToolEnv(render_mode="ascii")
    with pytest.raises(ValueError, match="valid macro-steps"):
        SubtaskEnv(macro_step="left.hand -> moon")


def test_bad_actions_rejected_and_state_untouched() -> None:
    env = ToolEnv()
    env.reset(seed=0)
    before = env.world.body_poses().copy()
    for bad, err in (([0.0] * 5, ValueError), ([np.nan] * 6, ValueError), ([np.inf] + [0.0] * 5, ValueError)):
        with pytest.raises(err):
            env.step(np.array(bad))
    np.testing.assert_array_equal(env.world.body_poses(), before)
    obs, *_ = env.step(np.full(6, 7.0))  # finite out-of-range actions are clipped, never NaN
    assert np.all(np.isfinite(obs["proprio"]))


def test_reset_seed_deterministic() -> None:
    env = ToolEnv(inputs="state")
    a, _ = env.reset(seed=5)
    b, _ = env.reset(seed=5)
    c, _ = env.reset(seed=6)
    np.testing.assert_array_equal(a["state"], b["state"])
    assert not np.array_equal(a["state"], c["state"])


def test_subtask_reward_is_progress_plus_bonus() -> None:
    env = SubtaskEnv(macro_step="right.hand -> crossbar.0", inputs="state", success_bonus=5.0)
    env.reset(seed=0)
    d0 = env.world.distance(env.macro_step)
    _, reward, terminated, truncated, info = env.step(np.array([0, 0, 0, 0.5, 0.0, 0.0]))
    d1 = env.world.distance(env.macro_step)
    assert reward == pytest.approx(10.0 * (d0 - d1))
    assert not terminated and not truncated and info["distance"] == pytest.approx(d1)


def test_subtask_release_and_start_pool() -> None:
    env = SubtaskEnv(macro_step=MacroStep("release", "left"), inputs="state", max_steps=5)
    env.reset(seed=0)
    pool = [env.world.get_state()]
    env.set_start_states(pool)
    env.reset(seed=1)
    assert env.world.get_state().backend.equals(pool[0].backend)
    _, _, terminated, _, info = env.step(np.zeros(6))
    assert terminated and info["is_success"]


def test_subtask_start_index_picks_a_start_state_and_checks_it() -> None:
    env = SubtaskEnv(macro_step=MacroStep("release", "left"), inputs="state", max_steps=5)
    with pytest.raises(ValueError, match="needs start_states"):
        env.reset(seed=0, options={"start_index": 0})
    states = []
    for seed in (0, 1):
        env.reset(seed=seed)
        states.append(env.world.get_state())
    env.set_start_states(states)
    for index in (1, 0, 1):
        env.reset(seed=7, options={"start_index": index})
        assert env.world.get_state().backend.equals(states[index].backend)
    for bad in (2, -1, 0.5, True):
        with pytest.raises(ValueError, match=r"start_index'\] must be an integer in \[0, 2\)"):
            env.reset(seed=0, options={"start_index": bad})


def test_subtask_truncates_at_cap() -> None:
    env = SubtaskEnv(inputs="state", max_steps=3)
    env.reset(seed=0)
    flags = [env.step(np.zeros(6))[3] for _ in range(3)]
    assert flags == [False, False, True]


def test_frame_stack_keeps_proprio() -> None:
    env = FrameStackImage(ToolEnv(), k=4)
    obs, _ = env.reset(seed=0)
    assert obs["image"].shape == (4, 84, 84, 3) and obs["proprio"].shape == (12,)
    first = obs["image"][-1].copy()
    obs, *_ = env.step(np.ones(6, dtype=np.float32))
    np.testing.assert_array_equal(obs["image"][-2], first)
    assert env.observation_space.contains(obs)


def test_human_render_headless() -> None:
    env = ToolEnv(render_mode="human", max_steps=2)
    env.reset(seed=0)
    env.step(np.zeros(6))
    env.close()
    env.close()


def test_manager_env_truncates_a_macro_step_whose_physics_blows_up(monkeypatch: pytest.MonkeyPatch) -> None:
    """A blown-up macro-step fails and ends the episode (no exception); reset starts a new one."""
    from flatland_tools.envs.manager_env import ManagerEnv
    from flatland_tools.macro_steps import RELEASE
    from flatland_tools.world import PhysicsError, World

    env = ManagerEnv(inputs="state")
    env.reset(seed=0)
    reach = next(i for i, m in enumerate(env.macro_steps) if m.kind != RELEASE)

    def blow_up(self: World, commands: np.ndarray) -> None:
        raise PhysicsError("thrown")

    with monkeypatch.context() as patch:
        patch.setattr(World, "step", blow_up)
        _, reward, terminated, truncated, info = env.step(reach)
    assert (reward, terminated, truncated) == (0.0, False, True)
    assert info["physics_error"] == "thrown" and not info["macro_success"] and not info["is_success"]
    with pytest.raises(ResetNeeded):
        env.step(reach)
    env.reset(seed=0)
    _, _, _, _, info = env.step(reach)
    assert "physics_error" not in info
    env.close()
