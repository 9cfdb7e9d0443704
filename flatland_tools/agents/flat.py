"""The flat (non-hierarchical) baseline: one PPO policy on the whole task (`ToolEnv`), sparse reward.

It gets the same environment-step budget as a hierarchical run of the same profile
(``iterations * worker_steps``) and shows what the hierarchy buys.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from flatland_tools.agents.hrl import HRLConfig, StateKeyPolicy
from flatland_tools.agents.networks import MLPActorCritic, WorkerNet
from flatland_tools.agents.ppo import PPOConfig, evaluate_policy, make_vec_env, train_ppo
from flatland_tools.envs import FrameStackImage, ToolEnv


def make_tool_env(config: HRLConfig, max_steps: int = 4000) -> Any:
    env = ToolEnv(scene=config.scene, backend=config.backend, inputs=config.inputs, max_steps=max_steps)
    return FrameStackImage(env, config.frame_stack) if config.inputs != "state" else env


def train_flat(config: HRLConfig, total_steps: int | None = None, eval_episodes: int | None = None) -> dict[str, Any]:
    """Train flat PPO on `ToolEnv` and evaluate it greedily; returns steps, wall time, success."""
    torch.manual_seed(config.seed)
    steps = total_steps or config.iterations * config.worker_steps
    probe = make_tool_env(config)
    if config.inputs == "state":
        net: torch.nn.Module = MLPActorCritic(probe.observation_space["state"].shape[0], probe.action_space.shape[0])
        policy: torch.nn.Module = StateKeyPolicy(net)
    else:
        net = policy = WorkerNet.from_spaces(probe.observation_space, probe.action_space)
    envs = make_vec_env(lambda: make_tool_env(config), config.ppo.num_envs)
    ppo = PPOConfig(**{**config.ppo.to_dict(), "seed": config.seed})
    stats = train_ppo(envs, policy, ppo, steps)
    envs.close()
    episodes = eval_episodes or config.eval_episodes
    result = evaluate_policy(probe, policy, episodes=episodes, seed=10_000)
    probe.close()
    return {
        "env_steps": stats["global_step"],
        "wall_s": stats["time_s"],
        "train_episodes": len(stats["episode_returns"]),
        "train_success": float(np.mean(stats["episode_success"])) if stats["episode_success"] else 0.0,
        "eval_episodes": episodes,
        "eval_success": float(np.mean(result["success"])) if result["success"] else 0.0,
        "net": net.state_dict(),
    }
