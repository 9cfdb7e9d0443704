"""The flat (non-hierarchical) baseline: one PPO policy on the whole task (`ToolEnv`), sparse reward.

It gets the same environment-step budget as a hierarchical run of the same profile
(``iterations * worker_steps``) and shows what the hierarchy buys. A flat run directory holds
``config.json`` (the `HRLConfig` + ``"baseline": "flat"``), ``checkpoints/last.pt``
(:func:`flat_checkpoint`) and ``flat_summary.json``; :func:`load_flat_policy` rebuilds the policy
and :func:`evaluate_flat` runs it greedily on the same seeded layouts as the hierarchical evaluation.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from flatland_tools import runs
from flatland_tools.agents.devices import resolve_device, to_cpu
from flatland_tools.agents.hierarchy.checkpoint import load_module, shape_mismatch, trained_with
from flatland_tools.agents.hierarchy.evaluate import EvalResult
from flatland_tools.agents.hierarchy.trainer import HRLConfig, StateKeyPolicy, act_greedy
from flatland_tools.agents.hierarchy.workers import EndOnPhysicsError
from flatland_tools.agents.networks import MLPActorCritic, WorkerNet
from flatland_tools.agents.ppo.train import PPOConfig, evaluate_policy, make_vec_env, train_ppo
from flatland_tools.envs import FrameStackImage, ToolEnv
from flatland_tools.spec.layout_ranges import TEST

FLAT_FORMAT = "flatland_tools.flat/1"
"""The ``format`` key of a flat baseline's checkpoint."""

RUN_ONLY_KEYS = ("baseline", "init_from", "resumed_with", "scene_sha256")
"""Keys of a run's ``config.json`` that are not `HRLConfig` fields."""


def make_tool_env(
    config: HRLConfig, max_steps: int = 4000, backend: str | None = None, camera: str | None = None
) -> Any:
    """`ToolEnv` for `config` (+ frame stack for images); `backend` overrides the config's. A blown-up
    episode ends as a failure (`EndOnPhysicsError`), in training and evaluation alike."""
    env = ToolEnv(
        scene=config.scene,
        backend=backend or config.backend,
        inputs=config.inputs,
        camera=camera or config.image_camera(),
        max_steps=max_steps,
    )
    env = EndOnPhysicsError(env)
    return FrameStackImage(env, config.frame_stack) if config.inputs != "state" else env


def make_flat_net(config: HRLConfig, env: gym.Env) -> tuple[torch.nn.Module, torch.nn.Module]:
    """(network, policy): an MLP (wrapped to read ``obs["state"]``) for ``inputs="state"``, else the
    paper's Fig. 3 network, which is its own policy."""
    if config.inputs == "state":
        net = MLPActorCritic(env.observation_space["state"].shape[0], env.action_space.shape[0])
        return net, StateKeyPolicy(net)
    net = WorkerNet.from_spaces(env.observation_space, env.action_space)
    return net, net


def flat_checkpoint(config: HRLConfig, net_state: dict[str, Any]) -> dict[str, Any]:
    """The checkpoint of a flat run: format, network weights and the config they were built for."""
    return {"format": FLAT_FORMAT, "net": net_state, "config": config.to_dict()}


def train_flat(config: HRLConfig, total_steps: int | None = None, eval_episodes: int | None = None) -> dict[str, Any]:
    """Train flat PPO on `ToolEnv` and evaluate it greedily; returns steps, wall time, success."""
    torch.manual_seed(config.seed)
    steps = total_steps or config.iterations * config.worker_steps
    probe = make_tool_env(config)
    net, policy = make_flat_net(config, probe)
    net.to(resolve_device(config.device))  # the policy wraps `net` (or is it): it moves along
    envs = make_vec_env(lambda: make_tool_env(config), config.ppo.num_envs)
    ppo = PPOConfig(**{**config.ppo.to_dict(), "seed": config.seed})
    stats = train_ppo(envs, policy, ppo, steps)
    envs.close()
    episodes = eval_episodes or config.eval_episodes
    result = evaluate_policy(probe, policy, episodes=episodes, seed=TEST.seed(0))
    probe.close()
    return {
        "env_steps": stats["global_step"],
        "wall_s": stats["time_s"],
        "train_episodes": len(stats["episode_returns"]),
        "train_success": float(np.mean(stats["episode_success"])) if stats["episode_success"] else 0.0,
        "eval_episodes": episodes,
        "eval_success": float(np.mean(result["success"])) if result["success"] else 0.0,
        "net": to_cpu(net.state_dict()),
    }


@dataclass
class FlatPolicy:
    """A trained flat baseline: its config, network and the policy that acts on ToolEnv observations."""

    config: HRLConfig
    net: torch.nn.Module
    policy: torch.nn.Module


def is_flat_run(run_dir: Path, state: dict[str, Any] | None = None) -> bool:
    """Whether `run_dir` is a flat-baseline run: its checkpoint's format (`state`, if loaded) or its
    ``config.json`` (``"baseline": "flat"``) says so."""
    if state is not None and state.get("format") == FLAT_FORMAT:
        return True
    path = run_dir / runs.CONFIG
    if not path.is_file():
        return False
    config = runs.read_json(path)
    return isinstance(config, dict) and config.get("baseline") == "flat"


def _flat_run_config(run_dir: Path, state: dict[str, Any]) -> dict[str, Any]:
    """The config a flat checkpoint was trained with: the checkpoint's own (newer runs) checked
    against ``config.json``, or ``config.json`` alone (older runs)."""
    saved = state.get("config")
    path = run_dir / runs.CONFIG
    listed = runs.read_json(path) if path.is_file() or saved is None else None
    if listed is not None and not isinstance(listed, dict):
        raise runs.RunDirError(f"{path} is not a JSON object of HRLConfig fields")
    if saved is None:
        saved = listed
    elif listed is not None and shape_mismatch(saved, listed):
        raise ValueError(
            f"checkpoint {run_dir / runs.CHECKPOINT} was trained with {trained_with(saved)} but {path} says "
            f"{trained_with(listed)}"
        )
    return {k: v for k, v in saved.items() if k not in RUN_ONLY_KEYS}


def load_flat_policy(run_dir: Path, state: dict[str, Any] | None = None, device: str | None = None) -> FlatPolicy:
    """Rebuild the flat policy of `run_dir` (its checkpoint `state`, if already loaded) on `device`
    (``auto``, ``cpu``, ``cuda[:N]``; None: the one its config names).

    Raises `runs.RunDirError` (missing or corrupt files) or ``ValueError`` (not a flat checkpoint,
    or a network that does not fit the environment of the run's scene and inputs).
    """
    state = runs.load_checkpoint(run_dir) if state is None else state
    found = state.get("format")
    if found != FLAT_FORMAT:
        raise ValueError(f"{run_dir} is not a flat-baseline run (checkpoint format {found!r}, not {FLAT_FORMAT!r})")
    data = _flat_run_config(run_dir, state)
    config = HRLConfig.from_dict(data if device is None else {**data, "device": device})
    probe = make_tool_env(config)
    net, policy = make_flat_net(config, probe)
    probe.close()
    load_module(net, state["net"], "flat policy network", data, f"checkpoint {run_dir / runs.CHECKPOINT}")
    net.to(resolve_device(config.device)).eval()
    return FlatPolicy(config, net, policy)


def _run_episode(env: gym.Env, policy: torch.nn.Module, seed: int) -> tuple[bool, int]:
    """(success, control steps) of one greedy episode on the layout of `seed`."""
    obs, _ = env.reset(seed=seed)
    steps, done, info = 0, False, {}
    while not done:
        obs, _, terminated, truncated, info = env.step(act_greedy(policy, obs))
        steps += 1
        done = terminated or truncated
    return bool(info.get("is_success", False)), steps


def evaluate_flat(
    flat: FlatPolicy,
    episodes: int,
    seed: int = 0,
    backend: str | None = None,
    camera: str | None = None,
    max_steps: int = 4000,
) -> EvalResult:
    """Run the flat policy greedily on `ToolEnv` for `episodes` layouts (seeds ``seed + i``, the same
    layouts as `evaluate_sequence`), at most `max_steps` control steps (0.1 s) each.

    The result has no sub-tasks (no macro-steps): overall success and steps (over successes) only.
    """
    env = make_tool_env(flat.config, max_steps, backend, camera)
    per_episode, totals = [], []
    try:
        for ep in range(episodes):
            success, steps = _run_episode(env, flat.policy, seed + ep)
            per_episode.append({"seed": seed + ep, "success": success, "steps": steps, "macro_steps": []})
            if success:
                totals.append(steps)
    finally:
        env.close()
    return EvalResult(
        sequence=[],
        episodes=episodes,
        overall_success=len(totals) / max(episodes, 1),
        overall_steps_mean=float(np.mean(totals)) if totals else float("nan"),
        overall_steps_std=float(np.std(totals)) if totals else float("nan"),
        per_episode=per_episode,
    )
