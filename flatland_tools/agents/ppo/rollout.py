"""Collecting one PPO rollout from a gymnasium vector env into a :class:`RolloutBuffer`.

Autoreset and truncation (gymnasium 1.x vector envs)
----------------------------------------------------
Create vector envs with ``autoreset_mode=gymnasium.vector.AutoresetMode.SAME_STEP`` (see
:func:`make_vec_env`). Then a step that ends an episode already returns the *reset* observation,
and ``infos["final_obs"][i]`` holds the last observation of the finished episode. The loop
evaluates ``V(final_obs)`` for truncated (not terminated) envs and stores it in
``RolloutBuffer.final_values``; :func:`compute_gae` bootstraps from it. No step is wasted.

The gymnasium default, ``NEXT_STEP``, is also handled: there the step *after* an episode end ignores
its action, resets, and returns reward 0. The observation stored for that step is the final
observation, so its value (already computed while acting) is exactly the bootstrap value of the
truncated step before it; the reset step itself is marked ``valid = 0`` and masked out of the loss,
the advantage normalisation and the episode statistics. ``DISABLED`` mode is refused.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from torch import nn

from flatland_tools.agents.buffers import RolloutBuffer, obs_to_tensor
from flatland_tools.agents.ppo.update import compute_gae

__all__ = ["RolloutCarry", "autoreset_mode", "collect_rollout", "make_vec_env", "seeded_generator"]


def make_vec_env(
    env_fn: Callable[[], gym.Env],
    num_envs: int,
    asynchronous: bool = False,
    autoreset_mode: AutoresetMode = AutoresetMode.SAME_STEP,
) -> gym.vector.VectorEnv:
    """A ``SyncVectorEnv`` (or ``AsyncVectorEnv``) of ``num_envs`` copies, SAME_STEP autoreset by default."""
    fns = [env_fn for _ in range(num_envs)]
    cls = gym.vector.AsyncVectorEnv if asynchronous else gym.vector.SyncVectorEnv
    return cls(fns, autoreset_mode=autoreset_mode)


def seeded_generator(seed: int | None, device: torch.device | str = "cpu") -> torch.Generator:
    """A torch generator seeded with `seed`, or from fresh entropy when `seed` is None."""
    generator = torch.Generator(device=device)
    if seed is not None:
        generator.manual_seed(seed)
    else:
        generator.seed()
    return generator


def autoreset_mode(envs: gym.vector.VectorEnv) -> AutoresetMode:
    """The vector env's autoreset mode (gymnasium's default NEXT_STEP if unset); DISABLED is refused."""
    mode = envs.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
    mode = mode if isinstance(mode, AutoresetMode) else AutoresetMode(mode)
    if mode == AutoresetMode.DISABLED:
        raise ValueError("PPO needs an autoresetting vector env (SAME_STEP or NEXT_STEP), got DISABLED")
    return mode


def _stack_final_obs(final_obs: np.ndarray, idx: np.ndarray) -> Any:
    items = [final_obs[i] for i in idx]
    if isinstance(items[0], Mapping):
        return {k: np.stack([np.asarray(o[k]) for o in items]) for k in items[0]}
    return np.stack([np.asarray(o) for o in items])


def _success_flags(infos: Mapping[str, Any], mode: AutoresetMode, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(has_flag (N,), is_success (N,))`` of episodes that ended this step."""
    src = infos.get("final_info", {}) if mode == AutoresetMode.SAME_STEP else infos
    if "is_success" not in src:
        return np.zeros(n, bool), np.zeros(n, bool)
    has = np.asarray(src.get("_is_success", np.ones(n, bool)), dtype=bool)
    return has, np.asarray(src["is_success"], dtype=bool)


@dataclass
class RolloutCarry:
    """What one rollout hands to the next: the current observation, NEXT_STEP reset flags, episode tallies.

    ``episodes`` collects finished episodes: lists ``returns``, ``lengths``, ``end_steps``, ``success``.
    """

    next_obs: Any
    prev_done: np.ndarray
    ep_return: np.ndarray
    ep_length: np.ndarray
    global_step: int = 0
    episodes: dict[str, list] = field(
        default_factory=lambda: {"returns": [], "lengths": [], "end_steps": [], "success": []}
    )

    @classmethod
    def start(cls, envs: gym.vector.VectorEnv, seed: int | None = None) -> RolloutCarry:
        """Reset ``envs`` (with ``seed``) and start counting."""
        obs, _ = envs.reset(seed=seed)
        n = envs.num_envs
        return cls(obs, np.zeros(n, bool), np.zeros(n, np.float64), np.zeros(n, np.int64))


def collect_rollout(
    envs: gym.vector.VectorEnv,
    net: nn.Module,
    buf: RolloutBuffer,
    carry: RolloutCarry,
    gamma: float,
    gae_lambda: float,
    generator: torch.Generator | None = None,
) -> RolloutCarry:
    """Fill ``buf`` with ``buf.num_steps`` vector steps of ``net``'s policy, then its advantages and returns.

    Sets every field of :class:`RolloutBuffer` including ``advantages`` and ``returns`` (``(T, N)``).
    SAME_STEP: ``final_values[t, i] = V(infos["final_obs"][i])`` where env i truncated (and did not
    terminate) at step t. NEXT_STEP: ``valid[t, i] = 0`` for the reset step after an episode end.
    Actions sent to the env are clipped to the action space; the unclipped sample is stored.
    Finished episodes are appended to ``carry.episodes``. Returns the updated ``carry``.

    Everything stays on ``buf.device`` (the net's): per step one host-to-device copy of the
    observation, one of the step's rewards and flags, and one device-to-host copy of the action.
    """
    mode = autoreset_mode(envs)
    device = buf.device
    space = envs.single_action_space
    low, high = space.low, space.high  # type: ignore[attr-defined]
    n_envs = envs.num_envs
    eps = carry.episodes
    next_obs = carry.next_obs
    buf.final_values.zero_()
    with torch.no_grad():
        for t in range(buf.num_steps):
            carry.global_step += n_envs
            obs_t = obs_to_tensor(next_obs, device)  # one copy to the device, for the buffer and the net
            buf.set_obs(t, obs_t)
            valid = ~carry.prev_done if mode == AutoresetMode.NEXT_STEP else np.ones(n_envs, dtype=bool)
            action, logprob, _, value = net.get_action_and_value(obs_t, generator=generator)
            buf.actions[t], buf.logprobs[t], buf.values[t] = action, logprob, value
            next_obs, reward, term, trunc, infos = envs.step(np.clip(action.cpu().numpy(), low, high))
            term, trunc = np.asarray(term, bool), np.asarray(trunc, bool)
            flags = np.stack([valid, np.asarray(reward, np.float32), term, trunc]).astype(np.float32)
            buf.valid[t], buf.rewards[t], buf.terminations[t], buf.truncations[t] = torch.from_numpy(flags).to(device)

            if mode == AutoresetMode.SAME_STEP:
                boot = np.flatnonzero(trunc & ~term)
                if boot.size:
                    final = obs_to_tensor(_stack_final_obs(infos["final_obs"], boot), device)
                    buf.final_values[t, torch.as_tensor(boot, device=device)] = net.get_value(final).float()

            # episode bookkeeping (the reset steps of NEXT_STEP are not part of any episode)
            carry.ep_return += np.where(valid, reward, 0.0)
            carry.ep_length += valid
            done = (term | trunc) & valid
            if done.any():
                has_s, succ = _success_flags(infos, mode, n_envs)
                for i in np.flatnonzero(done):
                    eps["returns"].append(float(carry.ep_return[i]))
                    eps["lengths"].append(int(carry.ep_length[i]))
                    eps["end_steps"].append(carry.global_step)
                    if has_s[i]:
                        eps["success"].append(float(succ[i]))
                carry.ep_return[done] = 0.0
                carry.ep_length[done] = 0
            carry.prev_done = term | trunc

        next_value = net.get_value(obs_to_tensor(next_obs, device)).float()
        advantages, returns = compute_gae(
            buf.rewards,
            buf.values,
            buf.terminations,
            buf.truncations,
            next_value,
            gamma,
            gae_lambda,
            buf.final_values if mode == AutoresetMode.SAME_STEP else None,
        )
        buf.advantages.copy_(advantages)  # in place: the buffer may live in shared memory
        buf.returns.copy_(returns)
    carry.next_obs = next_obs
    return carry
