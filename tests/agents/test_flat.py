"""The flat baseline's environment ends a blown-up episode as a failure instead of ending the run."""

from __future__ import annotations

import numpy as np

from flatland_tools.agents.flat import make_tool_env
from flatland_tools.agents.profiles import profile_config


def test_a_blown_up_episode_ends_as_a_truncated_failure_and_the_env_resets() -> None:
    env = make_tool_env(profile_config("smoke", inputs="state"))
    first, _ = env.reset(seed=0)
    world = env.unwrapped.world
    state = world.get_state().backend
    state.poses[world.body_index["stem"], :2] = (3.0, 0.5)  # behind the World's back, past the right wall
    world.backend.set_state(state)
    obs, reward, terminated, truncated, info = env.step(np.zeros(6, np.float32))
    assert (reward, terminated, truncated, info["is_success"]) == (0.0, False, True, False)
    assert "body stem at [3.0, 0.5," in info["physics_error"]
    assert np.array_equal(obs["state"], first["state"])  # the last good observation, not NaN
    obs, _ = env.reset(seed=1)
    assert np.isfinite(obs["state"]).all()
    env.close()
