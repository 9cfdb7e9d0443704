"""Gymnasium ids of the environments, registered on ``import flatland_tools`` (as ale-py and
panda-gym do), so ``gym.make("flatland_tools:flatland_tools/ToolEnv-v0")`` works in a fresh
interpreter. Entry points are strings: registering imports no engine."""

from __future__ import annotations

ENV_IDS = ("flatland_tools/ToolEnv-v0", "flatland_tools/SubtaskEnv-v0", "flatland_tools/ManagerEnv-v0")
MAX_EPISODE_STEPS = {
    "flatland_tools/ToolEnv-v0": 4000,  # the paper's episode: control steps of 0.1 s
    "flatland_tools/SubtaskEnv-v0": 300,  # one macro-step's cap, control steps
    "flatland_tools/ManagerEnv-v0": 20,  # macro-steps per episode
}


def register_envs() -> None:
    """Register every id of `ENV_IDS` with gymnasium (once), with its ``max_episode_steps``."""
    from gymnasium.envs.registration import register, registry

    for env_id in ENV_IDS:
        if env_id not in registry:
            name = env_id.split("/")[1].removesuffix("-v0")
            register(id=env_id, entry_point=f"flatland_tools.envs:{name}", max_episode_steps=MAX_EPISODE_STEPS[env_id])
