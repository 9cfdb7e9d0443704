"""Wrappers: stack the last k image frames and keep the other keys as they are."""

from __future__ import annotations

from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class FrameStackImage(gym.ObservationWrapper):
    """Stack the last `k` frames of the ``image`` key on a new leading axis: (k, H, W, 3) uint8.

    Other keys (``proprio``) pass through unchanged. At reset the first frame is repeated k times.
    """

    def __init__(self, env: gym.Env, k: int = 4) -> None:
        super().__init__(env)
        if not isinstance(k, int) or k < 1:
            raise ValueError(f"k must be a positive integer, got {k!r}")
        space = env.observation_space
        if not isinstance(space, spaces.Dict) or "image" not in space.spaces:
            raise ValueError("FrameStackImage needs a Dict observation space with an 'image' key")
        image = space["image"]
        self.k = k
        self.observation_space = spaces.Dict(
            {
                **space.spaces,
                "image": spaces.Box(0, 255, (k, *image.shape), np.uint8),
            }
        )
        self._frames: deque[np.ndarray] = deque(maxlen=k)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._frames.clear()
        for _ in range(self.k):
            self._frames.append(obs["image"])
        return self._stacked(obs), info

    def observation(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        self._frames.append(observation["image"])
        return self._stacked(observation)

    def _stacked(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {**observation, "image": np.stack(self._frames)}
