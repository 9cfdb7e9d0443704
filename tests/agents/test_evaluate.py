"""Evaluation of a macro-step sequence: the first failed macro-step ends the episode."""

from __future__ import annotations

import numpy as np

from flatland_tools.agents.hierarchy.evaluate import evaluate_sequence, subtask_groups
from flatland_tools.agents.hierarchy.trainer import profile_config
from flatland_tools.macro_steps import MacroStep
from flatland_tools.oracle import OracleWorker, t_tool_plan
from flatland_tools.spec import resolve_scene
from flatland_tools.world import World


class IdleFirst:
    """The scripted oracle, except that every other macro-step attempt (the first, third, ...) sits still."""

    def __init__(self, world: World) -> None:
        self.oracle = OracleWorker(world)
        self.attempts = 0

    def begin(self, world: World, step: MacroStep) -> None:
        self.attempts += 1
        self.oracle.begin(world, step)

    def act(self, world: World, step: MacroStep, observe) -> np.ndarray:
        if self.attempts % 2 == 1:
            return np.zeros(world.n_joints)
        return self.oracle.act(world, step, observe)


def test_the_first_failed_macro_step_ends_the_episode() -> None:
    config = profile_config("smoke", inputs="state")
    plan = t_tool_plan(resolve_scene(config.scene))
    idle_first = lambda world: IdleFirst(world)  # noqa: E731 (ManagerEnv builds it on its own world)
    # IdleFirst sits still on every other attempt, so each episode meets an idle macro-step that fails
    result = evaluate_sequence(config, plan, idle_first, episodes=2, seed=6, max_worker_steps=100)
    assert result.overall_success == 0.0
    for episode in result.per_episode:  # the records stop at the first failure, before the plan's end
        records = episode["macro_steps"]
        assert not records[-1]["success"] and all(r["success"] for r in records[:-1])
        assert len(records) < len(plan) and records[-1]["steps"] == 100
    assert len(result.subtask_success) == len(subtask_groups(plan))
    assert np.isnan(result.subtask_success[-1]) and np.isnan(result.overall_steps_mean)
