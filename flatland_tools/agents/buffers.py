"""Preallocated torch buffers: an on-policy :class:`RolloutBuffer` (PPO), a :class:`ReplayBuffer`
(DDQN) and a :class:`LabelledBuffer` (distillation).

Observations keep the dtype of their gymnasium space (uint8 images stay uint8: a PPO rollout of
8 x 128 stacked 4x84x84x3 frames is 87 MB as uint8, 347 MB as float32). ``Dict`` observation spaces
are stored as one tensor per key; ``Box`` spaces as a single tensor.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from flatland_tools.agents.networks import Obs

__all__ = ["LabelledBuffer", "ReplayBuffer", "RolloutBuffer", "obs_to_tensor", "torch_dtype"]


def torch_dtype(dtype: Any) -> torch.dtype:
    """The torch dtype matching a numpy dtype (``np.uint8 -> torch.uint8``; float64 -> float32)."""
    dt = np.dtype(dtype)
    if dt == np.float64:
        return torch.float32
    return torch.from_numpy(np.zeros(0, dtype=dt)).dtype


def obs_to_tensor(obs: Any, device: torch.device | str = "cpu") -> Obs:
    """Convert a (batched) numpy observation, or a dict of them, to torch without changing integer dtypes.

    float64 arrays become float32; uint8 stays uint8.
    """
    if isinstance(obs, Mapping):
        return {k: obs_to_tensor(v, device) for k, v in obs.items()}  # type: ignore[misc]
    if isinstance(obs, torch.Tensor):
        return obs.to(device)
    arr = np.asarray(obs)
    if arr.dtype == np.float64:
        arr = arr.astype(np.float32)
    return torch.as_tensor(arr, device=device)


def _alloc(space: gym.Space, lead: tuple[int, ...], device: torch.device | str) -> Obs:
    if isinstance(space, gym.spaces.Dict):
        return {k: _alloc(s, lead, device) for k, s in space.spaces.items()}  # type: ignore[misc]
    if isinstance(space, gym.spaces.Box | gym.spaces.MultiBinary | gym.spaces.MultiDiscrete | gym.spaces.Discrete):
        shape = tuple(space.shape or ())
        return torch.zeros((*lead, *shape), dtype=torch_dtype(space.dtype), device=device)
    raise TypeError(f"unsupported observation space {space!r} (use Box, Discrete, Multi* or a Dict of them)")


def _assign(dst: Obs, index: Any, src: Any) -> None:
    if isinstance(dst, dict):
        for k, v in dst.items():
            _assign(v, index, src[k])
    else:
        dst[index] = torch.as_tensor(np.asarray(src) if not isinstance(src, torch.Tensor) else src).to(dst)


def _index(obs: Obs, index: Any) -> Obs:
    if isinstance(obs, dict):
        return {k: _index(v, index) for k, v in obs.items()}  # type: ignore[misc]
    return obs[index]


def _flatten2(obs: Obs) -> Obs:
    if isinstance(obs, dict):
        return {k: _flatten2(v) for k, v in obs.items()}  # type: ignore[misc]
    return obs.reshape(-1, *obs.shape[2:])


class RolloutBuffer:
    """One PPO rollout: ``num_steps`` x ``num_envs`` transitions, preallocated.

    Fields (all ``(T, N)`` unless noted; T = num_steps, N = num_envs):
        obs: observation *before* step t, ``(T, N, *obs_shape)`` in the space dtype (dict per key);
        actions ``(T, N, A)`` float32 (the unclipped Gaussian sample); logprobs; values ``V(obs_t)``;
        rewards; terminations, truncations (float 0/1);
        final_values: ``V(final observation)`` where step t truncated (SAME_STEP autoreset), else 0;
        valid: 1 for a real transition, 0 for the NEXT_STEP-autoreset "reset" step (masked in the loss);
        advantages, returns: filled by ``ppo.collect_rollout`` (GAE).
    """

    def __init__(
        self,
        num_steps: int,
        num_envs: int,
        observation_space: gym.Space,
        action_shape: tuple[int, ...],
        device: torch.device | str = "cpu",
    ) -> None:
        self.num_steps, self.num_envs, self.device = int(num_steps), int(num_envs), torch.device(device)
        lead = (self.num_steps, self.num_envs)
        self.obs = _alloc(observation_space, lead, self.device)
        f32 = {"dtype": torch.float32, "device": self.device}
        self.actions = torch.zeros((*lead, *action_shape), **f32)
        self.logprobs = torch.zeros(lead, **f32)
        self.values = torch.zeros(lead, **f32)
        self.rewards = torch.zeros(lead, **f32)
        self.terminations = torch.zeros(lead, **f32)
        self.truncations = torch.zeros(lead, **f32)
        self.final_values = torch.zeros(lead, **f32)
        self.valid = torch.ones(lead, **f32)
        self.advantages = torch.zeros(lead, **f32)
        self.returns = torch.zeros(lead, **f32)

    def share_memory_(self) -> RolloutBuffer:
        """Move every tensor to shared memory (in place), so another process can fill the buffer."""
        for value in vars(self).values():
            if isinstance(value, torch.Tensor):
                value.share_memory_()
            elif isinstance(value, dict):
                for tensor in value.values():
                    tensor.share_memory_()
        return self

    def copy_(self, other: RolloutBuffer) -> RolloutBuffer:
        """Copy every tensor of `other` (same shapes, any device) into this buffer, in place."""
        for name, value in vars(self).items():
            if isinstance(value, torch.Tensor):
                value.copy_(getattr(other, name))
            elif isinstance(value, dict):
                for key, tensor in value.items():
                    tensor.copy_(getattr(other, name)[key])
        return self

    def set_obs(self, t: int, obs: Any) -> None:
        """Store the batched observation (numpy or torch, dict or array) at step ``t``."""
        _assign(self.obs, t, obs)

    def flat_obs(self) -> Obs:
        """Observations reshaped to ``(T*N, *obs_shape)`` (views, no copy)."""
        return _flatten2(self.obs)

    @staticmethod
    def index_obs(obs: Obs, index: torch.Tensor) -> Obs:
        """Select rows ``index`` of a flat observation (tensor or dict of tensors)."""
        return _index(obs, index)


class ReplayBuffer:
    """Ring buffer of SMDP transitions ``(obs, action, reward, next_obs, done, duration, next_mask)``.

    ``done`` is *termination* (no bootstrap); a truncated transition is stored with ``done=0``.
    ``duration`` is the number of primitive steps the macro-step took (1 for an ordinary MDP).
    Shapes: obs/next_obs ``(capacity, *obs_shape)`` (float32 by default), action int64, reward and
    done float32, duration int64, all ``(capacity,)``; ``next_mask`` bool ``(capacity, n_actions)`` (the
    actions allowed at ``next_obs``; all True unless given). Once full, new transitions overwrite the oldest.
    """

    def __init__(
        self,
        capacity: int,
        obs_shape: tuple[int, ...] | int,
        device: torch.device | str = "cpu",
        obs_dtype: torch.dtype = torch.float32,
        n_actions: int = 1,
    ) -> None:
        if capacity < 1:
            raise ValueError("capacity must be >= 1")
        shape = (obs_shape,) if isinstance(obs_shape, int) else tuple(obs_shape)
        self.capacity, self.obs_shape, self.device = int(capacity), shape, torch.device(device)
        self.obs = torch.zeros((self.capacity, *shape), dtype=obs_dtype, device=self.device)
        self.next_obs = torch.zeros_like(self.obs)
        self.actions = torch.zeros(self.capacity, dtype=torch.int64, device=self.device)
        self.rewards = torch.zeros(self.capacity, dtype=torch.float32, device=self.device)
        self.dones = torch.zeros(self.capacity, dtype=torch.float32, device=self.device)
        self.durations = torch.ones(self.capacity, dtype=torch.int64, device=self.device)
        self.next_masks = torch.ones((self.capacity, max(1, int(n_actions))), dtype=torch.bool, device=self.device)
        self.pos = 0  # next slot to write
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(
        self,
        obs: Any,
        action: int,
        reward: float,
        next_obs: Any,
        done: bool,
        duration: int = 1,
        next_mask: Any = None,
    ) -> None:
        """Store one transition (``obs``/``next_obs``: array-like of ``obs_shape``; ``next_mask``:
        bool ``(n_actions,)`` of the actions allowed at ``next_obs``, None for all)."""
        i = self.pos
        mask = True if next_mask is None else torch.as_tensor(np.asarray(next_mask, dtype=bool), device=self.device)
        self.next_masks[i] = mask
        self.obs[i] = torch.as_tensor(np.asarray(obs)).to(self.obs)
        self.next_obs[i] = torch.as_tensor(np.asarray(next_obs)).to(self.obs)
        self.actions[i] = int(action)
        self.rewards[i] = float(reward)
        self.dones[i] = float(bool(done))
        self.durations[i] = int(duration)
        self.pos = (self.pos + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """A uniform minibatch (without replacement when ``batch_size <= len(self)``).

        Returns a dict with ``obs (B, *obs_shape)``, ``actions (B,)``, ``rewards (B,)``,
        ``next_obs (B, *obs_shape)``, ``dones (B,)``, ``durations (B,)``, ``next_masks (B, n_actions)``.
        """
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        if batch_size <= self.size:
            idx = torch.randperm(self.size, generator=generator)[:batch_size]
        else:
            idx = torch.randint(self.size, (batch_size,), generator=generator)
        idx = idx.to(self.device)
        return {
            "obs": self.obs[idx],
            "actions": self.actions[idx],
            "rewards": self.rewards[idx],
            "next_obs": self.next_obs[idx],
            "dones": self.dones[idx],
            "durations": self.durations[idx],
            "next_masks": self.next_masks[idx],
        }

    def state_dict(self) -> dict[str, Any]:
        """Tensors (only the filled part) and ints: loadable with ``torch.load(weights_only=True)``."""
        n = self.size
        return {
            "capacity": self.capacity,
            "pos": self.pos,
            "size": n,
            "obs": self.obs[:n].cpu().clone(),
            "next_obs": self.next_obs[:n].cpu().clone(),
            "actions": self.actions[:n].cpu().clone(),
            "rewards": self.rewards[:n].cpu().clone(),
            "dones": self.dones[:n].cpu().clone(),
            "durations": self.durations[:n].cpu().clone(),
            "next_masks": self.next_masks[:n].cpu().clone(),
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore from :meth:`state_dict` (capacity must match)."""
        if int(state["capacity"]) != self.capacity:
            raise ValueError(f"capacity mismatch: checkpoint {state['capacity']} vs buffer {self.capacity}")
        n = int(state["size"])
        for name in ("obs", "next_obs", "actions", "rewards", "dones", "durations"):
            getattr(self, name)[:n] = state[name].to(self.device)
        if "next_masks" in state:
            self.next_masks[:n] = state["next_masks"].to(self.device)
        self.size, self.pos = n, int(state["pos"])


class LabelledBuffer:
    """Ring buffer of (observation, action label) pairs, stored as tensors on `device`: DAgger's
    student observations and their teacher's actions."""

    def __init__(self, capacity: int, device: torch.device | str = "cpu") -> None:
        self.capacity = capacity
        self.device = torch.device(device)
        self.obs: dict[str, torch.Tensor] = {}
        self.actions: torch.Tensor | None = None
        self.size = 0
        self.pos = 0

    def add_batch(self, obs: dict[str, torch.Tensor], actions: torch.Tensor) -> None:
        """Append N pairs at once (`obs`: tensors ``(N, ...)``, `actions` ``(N, A)``), in row order, as N
        single appends would (only the last `capacity` if N is larger)."""
        n = actions.shape[0]
        if self.actions is None:
            self.obs = {
                k: torch.zeros((self.capacity, *v.shape[1:]), dtype=v.dtype, device=self.device) for k, v in obs.items()
            }
            self.actions = torch.zeros((self.capacity, *actions.shape[1:]), device=self.device)
        skip = max(0, n - self.capacity)
        index = (self.pos + skip + torch.arange(n - skip)) % self.capacity
        index = index.to(self.device)
        for k, v in obs.items():
            self.obs[k][index] = v[skip:].to(self.device)
        self.actions[index] = actions[skip:].to(self.device, torch.float32)
        self.pos = (self.pos + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def minibatches(
        self, batch_size: int, generator: torch.Generator, samples: int | None = None
    ) -> Iterator[tuple[dict[str, torch.Tensor], torch.Tensor]]:
        """Minibatches of a random order of the data, `samples` in all (default: every sample once;
        more than the data set holds: several passes). The order is drawn on the CPU (`generator`), so
        it is the same on every device."""
        assert self.actions is not None
        total = self.size if samples is None else samples
        passes = -(-total // self.size)
        order = torch.cat([torch.randperm(self.size, generator=generator) for _ in range(passes)])[:total]
        order = order.to(self.device)
        for start in range(0, total, batch_size):
            idx = order[start : start + batch_size]
            yield {k: v[idx] for k, v in self.obs.items()}, self.actions[idx]
