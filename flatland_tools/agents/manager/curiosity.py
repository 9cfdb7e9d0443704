"""Curiosity rewards: the manager's count-based novelty bonus and an optional RND bonus for workers.

* :class:`NoveltyBonus` -- the paper's curiosity reward for the manager (sec. 3.2: "If the macro step
  leads to a new state that the agent has not seen previously, then there will be some reward").
  Abstract states are hashable (tuples of connection bits); counts persist across episodes.
  ``mode="first_visit"`` pays ``scale`` on the first visit only (paper); ``mode="inverse_sqrt"``
  pays ``scale / sqrt(n)`` on the n-th visit.
* :class:`RND` -- random network distillation (Burda et al. 2018): the intrinsic reward is the error of
  a trained predictor against a fixed random target network; small conv nets on stacked uint8 frames
  (or MLPs on flat vectors).
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from flatland_tools.agents.networks import image_channels, layer_init, preprocess_image

__all__ = ["RND", "NoveltyBonus", "RunningMeanStd", "state_key"]


def state_key(state: Any) -> Hashable:
    """A hashable key with plain Python scalars for an abstract state (array, sequence or scalar).

    ``np.array([1, 0, 1])``, ``(1, 0, 1)`` and ``[True, False, True]`` all give ``(1, 0, 1)``-like tuples
    of Python ints/bools/floats, so checkpoints stay free of numpy objects.
    """
    if isinstance(state, np.ndarray | torch.Tensor):
        return tuple(np.asarray(state).reshape(-1).tolist())
    if isinstance(state, np.generic):
        return state.item()
    if isinstance(state, list | tuple):
        return tuple(state_key(s) for s in state)
    return state


class NoveltyBonus:
    """Count-based novelty bonus for abstract (hashable) states.

    Args:
        scale: bonus for a never-seen state.
        mode: ``"first_visit"`` (``scale`` once, then 0) or ``"inverse_sqrt"`` (``scale / sqrt(n)``
            on the n-th visit, n counted including this one).
    """

    MODES = ("first_visit", "inverse_sqrt")

    def __init__(self, scale: float = 1.0, mode: str = "first_visit") -> None:
        if mode not in self.MODES:
            raise ValueError(f"mode must be one of {self.MODES}, got {mode!r}")
        self.scale, self.mode = float(scale), mode
        self.counts: dict[Hashable, int] = {}

    def __len__(self) -> int:
        """Number of distinct states seen."""
        return len(self.counts)

    def count(self, state: Any) -> int:
        """How often ``state`` has been visited."""
        return self.counts.get(state_key(state), 0)

    def peek(self, state: Any) -> float:
        """The bonus a visit to ``state`` would pay now, without counting it."""
        n = self.count(state) + 1
        if self.mode == "first_visit":
            return self.scale if n == 1 else 0.0
        return self.scale / math.sqrt(n)

    def __call__(self, state: Any) -> float:
        """Count a visit to ``state`` and return its bonus."""
        b = self.peek(state)
        k = state_key(state)
        self.counts[k] = self.counts.get(k, 0) + 1
        return b

    def reset(self) -> None:
        """Forget all visits."""
        self.counts.clear()

    def state_dict(self) -> dict[str, Any]:
        """Primitives only: ``scale``, ``mode``, ``states`` (list of keys) and ``counts`` (list of ints)."""
        return {
            "scale": self.scale,
            "mode": self.mode,
            "states": list(self.counts.keys()),
            "counts": list(self.counts.values()),
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore from :meth:`state_dict`."""
        self.scale, self.mode = float(state["scale"]), str(state["mode"])
        self.counts = {state_key(s): int(c) for s, c in zip(state["states"], state["counts"], strict=True)}


class RunningMeanStd:
    """Running mean and variance (parallel algorithm of Chan et al.) of a scalar stream."""

    def __init__(self, epsilon: float = 1e-4) -> None:
        self.mean, self.var, self.count = 0.0, 1.0, float(epsilon)

    def update(self, x: torch.Tensor | np.ndarray | Iterable[float]) -> None:
        """Fold a batch of values into the statistics."""
        arr = np.asarray(x.detach().cpu() if isinstance(x, torch.Tensor) else x, dtype=np.float64).reshape(-1)
        if arr.size == 0:
            return
        b_mean, b_var, b_n = float(arr.mean()), float(arr.var()), float(arr.size)
        delta, tot = b_mean - self.mean, self.count + b_n
        m2 = self.var * self.count + b_var * b_n + delta**2 * self.count * b_n / tot
        self.mean, self.var, self.count = self.mean + delta * b_n / tot, m2 / tot, tot

    @property
    def std(self) -> float:
        return math.sqrt(self.var)

    def state_dict(self) -> dict[str, float]:
        return {"mean": self.mean, "var": self.var, "count": self.count}

    def load_state_dict(self, state: Mapping[str, float]) -> None:
        self.mean, self.var, self.count = float(state["mean"]), float(state["var"]), float(state["count"])


class RND(nn.Module):
    """Random network distillation bonus.

    Args:
        obs_shape: unbatched observation shape: an image ``(F, H, W, C)`` / ``(H, W, C)`` (uint8,
            0..255; conv nets 16@8x8/4, 32@4x4/2) or a flat vector ``(D,)`` (MLPs, 64 hidden).
        feature_dim: size of the embedding the predictor must match.
        normalize: divide the intrinsic reward by a running std of past rewards.

    ``forward(obs (B, *obs_shape)) -> error (B,)`` with gradients into the predictor (use
    ``loss(obs)`` to train it; the target is frozen). ``intrinsic_reward(obs) -> (B,)`` has no grad.
    """

    def __init__(self, obs_shape: Sequence[int], feature_dim: int = 64, normalize: bool = True) -> None:
        super().__init__()
        self.obs_shape = tuple(int(s) for s in obs_shape)
        self.is_image = len(self.obs_shape) in (3, 4)
        self.target = self._body(feature_dim, predictor=False)
        self.predictor = self._body(feature_dim, predictor=True)
        self.target.requires_grad_(False)
        self.normalize = normalize
        self.reward_rms = RunningMeanStd()

    def _body(self, feature_dim: int, predictor: bool) -> nn.Sequential:
        if self.is_image:
            c, h, w = image_channels(self.obs_shape)
            conv = nn.Sequential(
                layer_init(nn.Conv2d(c, 16, 8, stride=4)),
                nn.LeakyReLU(),
                layer_init(nn.Conv2d(16, 32, 4, stride=2)),
                nn.LeakyReLU(),
                nn.Flatten(),
            )
            with torch.no_grad():
                n = conv(torch.zeros(1, c, h, w)).shape[1]
        else:
            n = int(np.prod(self.obs_shape))
            conv = nn.Sequential(nn.Flatten(), layer_init(nn.Linear(n, 64)), nn.LeakyReLU())
            n = 64
        head: list[nn.Module] = [layer_init(nn.Linear(n, feature_dim), std=1.0)]
        if predictor:  # the predictor is a little deeper than the target (as in the RND paper)
            head = [layer_init(nn.Linear(n, feature_dim)), nn.ReLU(), layer_init(nn.Linear(feature_dim, feature_dim))]
        return nn.Sequential(*conv, *head)

    def _prep(self, obs: torch.Tensor) -> torch.Tensor:
        return preprocess_image(obs) if self.is_image else obs.float()

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Per-sample squared prediction error, mean over features: ``(B,)``."""
        x = self._prep(obs)
        with torch.no_grad():
            t = self.target(x)
        return (self.predictor(x) - t).pow(2).mean(dim=1)

    def loss(self, obs: torch.Tensor) -> torch.Tensor:
        """Scalar predictor loss on a batch (minimise it with an optimizer over ``self.predictor``)."""
        return self.forward(obs).mean()

    def intrinsic_reward(self, obs: torch.Tensor, update_stats: bool = True) -> torch.Tensor:
        """Novelty bonus ``(B,)``: prediction error, divided by its running std if ``normalize``."""
        with torch.no_grad():
            err = self.forward(obs)
        if not self.normalize:
            return err
        if update_stats:
            self.reward_rms.update(err)
        return err / (self.reward_rms.std + 1e-8)
