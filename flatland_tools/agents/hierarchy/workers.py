"""Workers: one macro-step's environment, network and policy, and running it k times."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from flatland_tools.agents.buffers import obs_to_tensor
from flatland_tools.agents.config import HRLConfig
from flatland_tools.agents.devices import module_device
from flatland_tools.agents.manager.planning import Node
from flatland_tools.agents.networks import MLPActorCritic, WorkerNet
from flatland_tools.envs import FrameStackImage, SubtaskEnv
from flatland_tools.macro_steps import MacroStep
from flatland_tools.world import PhysicsError, World, WorldState


class EndOnPhysicsError(gym.Wrapper):
    """A training env whose physics blows up (`PhysicsError`: a body thrown or pushed through a
    wall) ends the episode as a truncated failure instead of ending the run; the next call must be
    ``reset``. ``info["physics_error"]`` holds the message. (`ManagerEnv` does the same itself, so
    that its info keeps the macro-step's fields.)"""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._last: tuple[Any, dict[str, Any]] | None = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._last = (obs, info)
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        try:
            obs, reward, terminated, truncated, info = self.env.step(action)
        except PhysicsError as exc:
            if self._last is None:
                raise
            obs, info = self._last
            return obs, 0.0, False, True, {**info, "is_success": False, "physics_error": str(exc)}
        self._last = (obs, info)
        return obs, reward, terminated, truncated, info


def make_subtask_env(config: HRLConfig, macro: MacroStep, pool: list[WorldState] | None) -> gym.Env:
    """The worker's environment: `SubtaskEnv` (+ frame stack for images), a blown-up episode ending
    as a failure (`EndOnPhysicsError`)."""
    env = SubtaskEnv(
        scene=config.scene,
        backend=config.backend,
        inputs=config.inputs,
        camera=config.image_camera(),
        macro_step=macro,
        start_states=pool,
        max_steps=config.worker_max_steps,
        approach_scale=config.goal_approach_scale,
    )
    env = EndOnPhysicsError(env)
    return FrameStackImage(env, config.frame_stack) if config.inputs != "state" else env


def make_worker_net(config: HRLConfig, env: gym.Env) -> torch.nn.Module:
    """The paper's network for pixels (vision or vision+proprio); an MLP for the ``state`` input."""
    if config.inputs == "state":
        obs_dim = env.observation_space["state"].shape[0]
        return MLPActorCritic(obs_dim, env.action_space.shape[0], hidden=128)
    return WorkerNet.from_spaces(env.observation_space, env.action_space)


class StateKeyPolicy(torch.nn.Module):
    """Adapts an MLP actor-critic to the ``Dict({"state": ...})`` observations of ``inputs="state"``."""

    def __init__(self, net: MLPActorCritic) -> None:
        super().__init__()
        self.net = net

    def get_value(self, obs: Any) -> torch.Tensor:
        return self.net.get_value(obs["state"])

    def get_action_and_value(self, obs: Any, action: Any = None, **kwargs: Any) -> Any:
        return self.net.get_action_and_value(obs["state"], action, **kwargs)


@dataclass
class Worker:
    """One macro-step's policy, its optimizer, and its training record."""

    macro: MacroStep
    net: torch.nn.Module
    optimizer: torch.optim.Optimizer
    steps: int = 0
    rewards: list[float] = field(default_factory=list)
    """Mean episode return of each training chunk (for the Fig. 4 curves)."""
    success: list[float] = field(default_factory=list)

    def policy(self) -> torch.nn.Module:
        return StateKeyPolicy(self.net) if isinstance(self.net, MLPActorCritic) else self.net


def act_greedy(policy: torch.nn.Module, obs: dict[str, np.ndarray]) -> np.ndarray:
    """The policy's mean action for one observation, computed on the policy's device, clipped to [-1, 1]."""
    with torch.no_grad():
        batch = {k: v.unsqueeze(0) for k, v in obs_to_tensor(obs, module_device(policy)).items()}
        action, *_ = policy.get_action_and_value(batch, deterministic=True)
    return np.clip(action[0].cpu().numpy(), -1.0, 1.0)


def run_worker(
    config: HRLConfig,
    worker: Worker | None,
    macro: MacroStep,
    pool: list[WorldState] | None,
    seed: int,
    in_turn: bool = False,
    runs: int | None = None,
) -> list[tuple[bool, int, WorldState, Node, float]]:
    """Run the worker greedily k times (`runs` times if given; release macro-steps need no
    worker), each from a start state drawn from `pool` or, `in_turn`, from the pool's states one
    after another (cycling if there are fewer), so that no start state is left out by chance.

    Returns (success, steps, end state, end abstract state, closeness) per run, where closeness is
    1 on success, else the fraction of the macro-step's starting distance the worker closed; the
    end state's ``history`` is its start state's plus this macro-step.
    """
    env = make_subtask_env(config, macro, pool)
    results = []
    for i in range(config.k_start_states if runs is None else runs):
        options = {"start_index": i % len(pool)} if in_turn and pool else None
        obs, info = env.reset(seed=seed + i, options=options)
        start_distance = info["distance"]
        done, steps = False, 0
        while not done:
            action = (
                np.zeros(env.action_space.shape, np.float32) if worker is None else act_greedy(worker.policy(), obs)
            )
            obs, _, terminated, truncated, info = env.step(action)
            steps += 1
            done = terminated or truncated
        world: World = env.unwrapped.world
        success = bool(info["is_success"])
        closed = 1.0 - info["distance"] / start_distance if start_distance > 0 else 0.0
        closeness = 1.0 if success else float(np.clip(closed, 0.0, 1.0))
        end = dataclasses.replace(world.get_state(), history=(*env.unwrapped.start_history, macro.label))
        results.append((success, steps, end, world.abstract_state(), closeness))
    env.close()
    return results
