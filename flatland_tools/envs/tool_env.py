"""`ToolEnv`: the whole task with primitive control and a sparse goal reward."""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ClosedEnvironmentError, ResetNeeded

from flatland_tools.backends.base import check_commands
from flatland_tools.envs.observation import Observer
from flatland_tools.render import HumanWindow, SchematicRenderer
from flatland_tools.spec import SceneSpec, resolve_scene
from flatland_tools.world import World


class FlatlandEnv(gym.Env):
    """Shared plumbing: scene and backend resolution, observation, rendering, action checks.

    NaN or infinite actions, or actions of the wrong shape, raise ``ValueError``; boolean or string
    actions raise ``TypeError`` (never silently turned into numbers); finite actions outside [-1, 1]
    are clipped. ``reset(options=...)`` takes a dict of the keys in `RESET_OPTIONS` (``TypeError``
    for a non-dict, ``ValueError`` naming the valid keys for others). Stepping after an episode ended
    (terminated or truncated) raises gymnasium's ``ResetNeeded``; any call but ``close()`` after
    ``close()`` raises gymnasium's ``ClosedEnvironmentError``; ``close()`` may be called twice.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"], "render_fps": 10}
    RESET_OPTIONS: ClassVar[tuple[str, ...]] = ()
    """The keys ``reset(options=...)`` accepts."""

    def __init__(
        self,
        scene: str | os.PathLike[str] | SceneSpec | None = None,
        backend: str = "pymunk",
        inputs: str = "vision+proprio",
        image_size: int = 84,
        camera: str = "schematic",
        render_mode: str | None = None,
        backend_options: dict[str, Any] | None = None,
    ) -> None:
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"unknown render_mode {render_mode!r}; valid values are {self.metadata['render_modes']}")
        self.spec_scene = resolve_scene(scene)
        self.world = World(self.spec_scene, backend, **(backend_options or {}))
        self.observer = Observer(self.world, inputs, image_size, camera)
        self.render_mode = render_mode
        self.inputs = inputs
        self._video_renderer: SchematicRenderer | None = None
        self._window: HumanWindow | None = None
        self._closed = False
        self._ended: str | None = None  # "terminated"/"truncated" once the episode is over

    def _check_action(self, action: Any) -> np.ndarray:
        assert isinstance(self.action_space, spaces.Box)
        return check_commands(action, self.action_space.shape[0])

    def _begin_reset(self, seed: int | None, options: Any) -> None:
        """Checks every ``reset`` runs first: open, options valid; then seeds ``np_random``."""
        self._require_open()
        check_options(type(self).__name__, options, self.RESET_OPTIONS)
        gym.Env.reset(self, seed=seed)
        self._ended = None

    def _begin_step(self) -> None:
        """Checks every ``step`` runs first: open, and the episode not over."""
        self._require_open()
        if self._ended is not None:
            raise ResetNeeded(
                f"{type(self).__name__}: this episode has ended ({self._ended}=True); call reset() before step()"
            )

    def _end_step(self, terminated: bool, truncated: bool) -> None:
        """Record whether the step just taken ended the episode."""
        if terminated or truncated:
            self._ended = "terminated" if terminated else "truncated"

    def _require_open(self) -> None:
        if self._closed:
            raise ClosedEnvironmentError(f"{type(self).__name__} is closed; make a new environment")

    def render(self) -> np.ndarray | None:
        self._require_open()
        if self.render_mode is None:
            return None
        if self._video_renderer is None:
            self._video_renderer = SchematicRenderer(self.spec_scene)
        frame = self._video_renderer.render(self.world.body_poses())
        if self.render_mode == "human":
            if self._window is None:
                self._window = HumanWindow(frame.shape[1], frame.shape[0], self.spec_scene.name)
            self._window.show(frame, self.metadata["render_fps"])
            return None
        return frame

    def close(self) -> None:
        if self._window is not None:
            self._window.close()
            self._window = None
        if not self._closed:
            self.world.close()
            self._closed = True


class ToolEnv(FlatlandEnv):
    """The whole task: 6 joint commands in [-1, 1] (plus, optionally, 2 release commands that drop a
    hand's tool when > 0.5); reward 1 and termination when the target reaches the goal band;
    truncation after `max_steps` control steps (0.1 s each)."""

    def __init__(self, *args: Any, max_steps: int = 4000, release_actions: bool = False, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if not isinstance(max_steps, int) or max_steps < 1:
            raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
        self.max_steps = max_steps
        self.release_actions = release_actions
        n = self.world.n_joints + (len(self.spec_scene.arms) if release_actions else 0)
        self.action_space = spaces.Box(-1.0, 1.0, (n,), np.float32)
        self.observation_space = self.observer.space
        self._steps = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        self._begin_reset(seed, options)
        self.world.reset(self.np_random)
        self._steps = 0
        return self.observer.observe(), self._info()

    def step(self, action: Any):
        self._begin_step()
        cmd = self._check_action(action)
        n = self.world.n_joints
        if self.release_actions:
            for arm, value in zip(self.spec_scene.arms, cmd[n:], strict=True):
                if value > 0.5:
                    self.world.release(arm.name)
        self.world.step(cmd[:n])
        self._steps += 1
        success = self.world.target_in_goal()
        truncated = not success and self._steps >= self.max_steps
        self._end_step(success, truncated)
        if self.render_mode == "human":
            self.render()
        return self.observer.observe(), float(success), success, truncated, self._info()

    def _info(self) -> dict[str, Any]:
        return {
            "is_success": self.world.target_in_goal(),
            "abstract_state": self.world.abstract_state(),
            "steps": self._steps,
        }


def check_options(env: str, options: Any, valid: tuple[str, ...]) -> None:
    """Raise ``TypeError`` unless `options` is None or a mapping, ``ValueError`` for keys not in `valid`."""
    if options is None:
        return
    if not isinstance(options, Mapping):
        raise TypeError(f"{env}.reset options must be a dict or None, got {type(options).__name__}")
    unknown = [k for k in options if k not in valid]
    if unknown:
        shown = ", ".join(repr(k)[:40] for k in unknown[:5])
        accepted = f"valid keys are {list(valid)}" if valid else "it takes no options"
        raise ValueError(f"{env}.reset got unknown option(s) {shown}; {accepted}")
