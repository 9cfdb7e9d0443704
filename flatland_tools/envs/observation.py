"""Observations built from a `World`, shared by every environment.

Input modes:
* ``"vision+proprio"``: ``{"image": (S, S, 3) uint8, "proprio": (2 * n_joints,) float32}``
* ``"vision"``: ``{"image": (S, S, 3) uint8}``
* ``"state"``: ``{"state": float32 vector}`` — proprio, salient positions and connection status,
  for fast non-pixel experiments.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from flatland_tools.render import SchematicRenderer
from flatland_tools.world import World

INPUT_MODES = ("vision+proprio", "vision", "state")
CAMERAS = ("schematic", "native")


def check_choice(name: str, value: str, valid: tuple[str, ...]) -> str:
    """Return `value` if valid, else raise a ValueError naming the argument and the valid values."""
    if value not in valid:
        raise ValueError(f"unknown {name} {value!r}; valid values are {list(valid)}")
    return value


class Observer:
    """Turns the world's current state into an observation of the chosen input mode."""

    def __init__(self, world: World, inputs: str = "vision+proprio", image_size: int = 84, camera: str = "schematic"):
        self.world = world
        self.inputs = check_choice("inputs", inputs, INPUT_MODES)
        self.camera = check_choice("camera", camera, CAMERAS)
        if not isinstance(image_size, int) or not 8 <= image_size <= 1024:
            raise ValueError(f"image_size must be an integer in [8, 1024], got {image_size!r}")
        self.image_size = image_size
        self._renderer = SchematicRenderer(world.spec, image_size, image_size) if inputs != "state" else None
        n_proprio = 2 * world.n_joints
        if inputs == "state":
            n_state = n_proprio + 2 * len(world.salient) + len(world.compatible_pairs)
            self.space = spaces.Dict({"state": spaces.Box(-np.inf, np.inf, (n_state,), np.float32)})
        else:
            parts = {"image": spaces.Box(0, 255, (image_size, image_size, 3), np.uint8)}
            if inputs == "vision+proprio":
                parts["proprio"] = spaces.Box(-np.inf, np.inf, (n_proprio,), np.float32)
            self.space = spaces.Dict(parts)

    def image(self) -> np.ndarray:
        """The observation image, (S, S, 3) uint8."""
        if self.camera == "native":
            return self.world.backend.render_native(self.image_size, self.image_size)
        assert self._renderer is not None
        return self._renderer.render(self.world.body_poses())

    def observe(self) -> dict[str, np.ndarray]:
        w = self.world
        if self.inputs == "state":
            parts = (w.proprio(), w.salient_positions().ravel(), w.connection_status())
            return {"state": np.concatenate(parts, dtype=np.float32)}
        obs = {"image": self.image()}
        if self.inputs == "vision+proprio":
            obs["proprio"] = w.proprio()
        return obs
