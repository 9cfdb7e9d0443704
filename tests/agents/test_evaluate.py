"""Evaluation of a macro-step sequence: strict (first failure ends the episode) and with retries."""

from __future__ import annotations

import numpy as np
import pytest

from flatland_tools.agents.hierarchy.evaluate import evaluate_sequence, subtask_groups
from flatland_tools.agents.hierarchy.trainer import profile_config
from flatland_tools.oracle import OracleWorker, t_tool_plan
from flatland_tools.spec import resolve_scene
from flatland_tools.world import MacroStep, World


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


def test_retries_recover_failures_that_left_the_abstract_state_unchanged() -> None:
    config = profile_config("smoke", inputs="state")
    plan = t_tool_plan(resolve_scene(config.scene))
    idle_first = lambda world: IdleFirst(world)  # noqa: E731 (ManagerEnv builds it on its own world)
    # layouts 6 and 7: the oracle solves them after an idle attempt (it solves 96 of 100 first time)
    strict = evaluate_sequence(config, plan, idle_first, episodes=2, seed=6, max_worker_steps=100)
    assert strict.overall_success == 0.0
    retried = evaluate_sequence(config, plan, idle_first, episodes=2, seed=6, max_worker_steps=300, retries=1)
    assert retried.overall_success == 1.0 and retried.retries == 1
    for episode in retried.per_episode:  # each worked macro-step failed once, then succeeded
        attempts = [r for r in episode["macro_steps"] if r["attempt"] == 1]
        assert attempts and all(r["success"] for r in attempts)
    assert len(retried.subtask_success) == len(subtask_groups(plan))
    with pytest.raises(ValueError, match="retries"):
        evaluate_sequence(config, plan, idle_first, episodes=1, retries=-1)
