"""`SubtaskEnv`: one macro-step for a worker, started from a pool of saved world states."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from flatland_tools.envs.tool_env import FlatlandEnv
from flatland_tools.macro_steps import GOAL, RELEASE, MacroStep, resolve_macro_step
from flatland_tools.world import WorldState


class SubtaskEnv(FlatlandEnv):
    """Carry out one macro-step with 6 joint commands in [-1, 1].

    Reward per step: ``progress_scale * (previous distance - distance)`` (metres) plus
    ``success_bonus`` on success. For the target-to-goal macro-step, ``approach_scale`` (0 = the
    paper's reward) adds the same kind of term for the distance from the target to the nearest tool
    magnet, so that a worker is paid for bringing a tool to the target before the target moves at all.
    Ends (terminated) on success, truncated after `max_steps`.
    Each reset starts from a state drawn from `start_states` (the k saved end states of the
    previous macro-step; ``options={"start_index": i}`` picks one), or from a fresh random layout
    when the pool is empty.
    A release macro-step succeeds on its first step whatever the action.
    """

    RESET_OPTIONS = ("start_index",)

    def __init__(
        self,
        *args: Any,
        macro_step: int | str | MacroStep | tuple[str, str] = "right.hand -> crossbar.0",
        start_states: Sequence[WorldState] | None = None,
        max_steps: int = 300,
        progress_scale: float = 10.0,
        success_bonus: float = 10.0,
        approach_scale: float = 0.0,
        **kwargs: Any,
    ) -> None:
        super().__init__(*args, **kwargs)
        if not isinstance(max_steps, int) or max_steps < 1:
            raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
        self.macro_step = resolve_macro_step(self.world.macro_steps, macro_step)
        self.max_steps = max_steps
        self.progress_scale = float(progress_scale)
        self.success_bonus = float(success_bonus)
        self.approach_scale = float(approach_scale) if self.macro_step.kind == GOAL else 0.0
        self.start_states: list[WorldState] = []
        self.set_start_states(start_states or [])
        self.start_history: tuple[str, ...] = ()
        """The `WorldState.history` of the state the current episode started from."""
        self.action_space = spaces.Box(-1.0, 1.0, (self.world.n_joints,), np.float32)
        self.observation_space = self.observer.space
        self._steps = 0
        self._distance = 0.0
        self._approach = 0.0

    def set_start_states(self, states: Sequence[WorldState]) -> None:
        """Replace the pool of start states (copied)."""
        self.start_states = [s.copy() for s in states]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        self._begin_reset(seed, options)
        if self.start_states:
            pick = self._start_index(options)
            self.world.set_state(self.start_states[pick])
            self.start_history = self.start_states[pick].history
        else:
            if options is not None and options.get("start_index") is not None:
                raise ValueError("options['start_index'] needs start_states; this env starts from fresh layouts")
            self.world.reset(self.np_random)
            self.start_history = ()
        self._steps = 0
        self._distance = self.world.distance(self.macro_step)
        self._approach = self._approach_distance()
        return self.observer.observe(), self._info()

    def _start_index(self, options: dict[str, Any] | None) -> int:
        """``options["start_index"]`` (checked), else a random index into `start_states`."""
        if options is None or options.get("start_index") is None:
            return int(self.np_random.integers(len(self.start_states)))
        index = options["start_index"]
        is_integer = isinstance(index, (int, np.integer)) and not isinstance(index, bool)
        if not is_integer or not 0 <= index < len(self.start_states):
            raise ValueError(
                f"options['start_index'] must be an integer in [0, {len(self.start_states)}) "
                f"(an index into start_states), got {index!r}"
            )
        return int(index)

    def step(self, action: Any):
        self._begin_step()
        cmd = self._check_action(action)
        if self.macro_step.kind == RELEASE:
            self.world.release(self.macro_step.a)
        self.world.step(cmd)
        self._steps += 1
        distance = self.world.distance(self.macro_step)
        success = self.world.success(self.macro_step)
        reward = self.progress_scale * (self._distance - distance) + (self.success_bonus if success else 0.0)
        self._distance = distance
        if self.approach_scale:
            approach = self._approach_distance()
            reward += self.approach_scale * (self._approach - approach)
            self._approach = approach
        truncated = not success and self._steps >= self.max_steps
        self._end_step(success, truncated)
        if self.render_mode == "human":
            self.render()
        return self.observer.observe(), float(reward), success, truncated, self._info()

    def _approach_distance(self) -> float:
        return min(self.world.tool_to_target_distance(), 10.0) if self.approach_scale else 0.0

    def _info(self) -> dict[str, Any]:
        return {
            "is_success": self.world.success(self.macro_step),
            "distance": self._distance,
            "macro_step": self.macro_step.label,
            "steps": self._steps,
        }
