"""`ManagerEnv`: the semi-MDP over macro-steps that the manager acts in.

Each action picks a macro-step; a worker policy (default: the scripted oracle) then acts with
primitive commands until the macro-step succeeds or its step cap is hit. The observation is the
connection status of every compatible magnet pair plus target-in-goal. Reward is the goal reward
only (novelty bonuses belong to the agent). ``info["primitive_steps"]`` is the number of control
steps the macro-step took, for an SMDP discount ``gamma ** primitive_steps``. A macro-step whose
physics blows up (`PhysicsError`) fails and truncates the episode, ``info["physics_error"]`` holding
the message; the next call must be ``reset``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
from gymnasium import spaces

from flatland_tools.envs.tool_env import FlatlandEnv
from flatland_tools.macro_steps import RELEASE, MacroStep
from flatland_tools.spec.errors import short
from flatland_tools.world import PhysicsError, World

Observe = Callable[[], dict[str, np.ndarray]]


class WorkerPolicy(Protocol):
    """What the manager delegates a macro-step to."""

    def begin(self, world: World, step: MacroStep) -> None:
        """Called once when a macro-step starts."""

    def act(self, world: World, step: MacroStep, observe: Observe) -> np.ndarray:
        """Joint commands (n_joints,) in [-1, 1]; `observe()` builds the env's observation on demand."""


def default_worker(world: World) -> WorkerPolicy:
    """The scripted oracle as a worker policy."""
    from flatland_tools.oracle import OracleWorker

    return OracleWorker(world)


class ManagerEnv(FlatlandEnv):
    """Discrete(len(macro_steps)) actions; Box(0, 1, (n_pairs + 1,)) observations."""

    def __init__(
        self,
        *args: Any,
        worker: WorkerPolicy | Callable[[World], WorkerPolicy] | None = None,
        max_macro_steps: int = 20,
        max_worker_steps: int = 300,
        max_primitive_steps: int = 4000,
        goal_reward: float = 1.0,
        **kwargs: Any,
    ) -> None:
        super().__init__(*args, **kwargs)
        for name, value in (
            ("max_macro_steps", max_macro_steps),
            ("max_worker_steps", max_worker_steps),
            ("max_primitive_steps", max_primitive_steps),
        ):
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if worker is None:
            worker = default_worker(self.world)
        elif not hasattr(worker, "act"):
            worker = worker(self.world)
        self.worker: WorkerPolicy = worker  # type: ignore[assignment]
        self.macro_steps = self.world.macro_steps
        self.max_macro_steps = max_macro_steps
        self.max_worker_steps = max_worker_steps
        self.max_primitive_steps = max_primitive_steps
        self.goal_reward = float(goal_reward)
        n_status = len(self.world.compatible_pairs) + 1
        self.action_space = spaces.Discrete(len(self.macro_steps))
        self.observation_space = spaces.Box(0.0, 1.0, (n_status,), np.float32)
        self._macro_count = 0
        self._primitive_count = 0
        self.frame_hook: Callable[[], None] | None = None
        """Called after every primitive step (e.g. to record video frames)."""

    def _obs(self) -> np.ndarray:
        return np.asarray(self.world.abstract_state(), dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        self._begin_reset(seed, options)
        self.world.reset(self.np_random)
        self._macro_count = 0
        self._primitive_count = 0
        return self._obs(), self._info(None, False, 0)

    def step(self, action: Any):
        self._begin_step()
        if isinstance(action, bool | np.bool_):  # True is not macro-step 1
            raise TypeError(f"manager action must be an integer, not a bool, got {action!r}")
        if not isinstance(action, int | np.integer) or not 0 <= int(action) < self.action_space.n:
            top = self.action_space.n - 1
            raise ValueError(f"manager action must be an integer in [0, {top}], got {short(action)}")
        macro = self.macro_steps[int(action)]
        self._macro_count += 1
        try:
            steps = self.run_macro_step(macro)
        except PhysicsError as exc:
            self._end_step(False, True)
            info = {**self._info(macro, False, 0), "is_success": False, "physics_error": str(exc)}
            return self._obs(), 0.0, False, True, info
        success = self.world.success(macro)
        done = self.world.target_in_goal()
        truncated = not done and (
            self._macro_count >= self.max_macro_steps or self._primitive_count >= self.max_primitive_steps
        )
        reward = self.goal_reward if done else 0.0
        self._end_step(done, truncated)
        return self._obs(), reward, done, truncated, self._info(macro, success, steps)

    def run_macro_step(self, macro: MacroStep) -> int:
        """Let the worker act until `macro` succeeds or a cap is hit; returns primitive steps taken."""
        world, steps = self.world, 0
        budget = min(self.max_worker_steps, self.max_primitive_steps - self._primitive_count)
        if macro.kind == RELEASE:
            world.release(macro.a)
            budget = min(budget, 1)
        else:
            self.worker.begin(world, macro)
        while steps < budget and not world.success(macro):
            if macro.kind == RELEASE:
                commands = np.zeros(world.n_joints)
            else:
                commands = self.worker.act(world, macro, self.observer.observe)
            world.step(commands)
            steps += 1
            if self.frame_hook is not None:
                self.frame_hook()
            if self.render_mode == "human":
                self.render()
        self._primitive_count += steps
        return steps

    def _info(self, macro: MacroStep | None, success: bool, steps: int) -> dict[str, Any]:
        return {
            "is_success": self.world.target_in_goal(),
            "macro_step": macro.label if macro else None,
            "macro_success": success,
            "primitive_steps": steps,
            "total_primitive_steps": self._primitive_count,
            "abstract_state": self.world.abstract_state(),
        }
