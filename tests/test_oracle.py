"""The scripted oracle: kinematics, the T plan end to end, every sub-task, and the preset's invariants."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from flatland_tools.macro_steps import GOAL, PAIR, RELEASE, MacroStep
from flatland_tools.oracle import (
    T_SUBTASKS,
    ArmModel,
    Oracle,
    dls_rates,
    run_macro_step,
    run_plan,
    single_stick_plan,
    t_tool_plan,
    t_tool_subtasks,
)
from flatland_tools.spec import paper_t_tool
from flatland_tools.spec.kinematics import hand_position
from flatland_tools.world import World


@pytest.fixture(scope="module")
def spec():
    return paper_t_tool()


@pytest.fixture(scope="module")
def world(spec):
    w = World(spec)
    yield w
    w.close()


# -- kinematics ----------------------------------------------------------------------------------------


def test_inverse_kinematics_round_trip(spec):
    arm = spec.arms[0]
    model = ArmModel.from_spec(spec, 0)
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(200):
        q = rng.uniform(model.lower + 0.1, model.upper - 0.1)
        wrist, phi = model.frame(q)
        sols, ok = model.solve(wrist, np.array([phi]))
        if not ok.any():
            continue  # a pose whose links cross a wall is rightly refused
        checked += 1
        for sol in sols[0][ok[0]]:
            np.testing.assert_allclose(hand_position(arm, sol), hand_position(arm, q), atol=1e-9)
        assert min(np.abs(sol - q).max() for sol in sols[0][ok[0]]) < 1e-9
    assert checked > 50


def test_scalar_and_batched_inverse_kinematics_agree(spec):
    model = ArmModel.from_spec(spec, 1)
    rng = np.random.default_rng(1)
    wrists = rng.uniform([0.6, -0.1], [1.9, 0.8], size=(300, 2))
    phis = rng.uniform(-np.pi, np.pi, size=300)
    q, ok = model.solve(wrists, phis)
    for k in range(300):
        for branch, sol in enumerate(model.solve_one(*wrists[k], phis[k])):
            assert (sol is not None) == ok[k, branch]
            if sol is not None:
                np.testing.assert_allclose(sol, q[k, branch], atol=1e-12)


def test_damped_least_squares_drops_joints_at_limits(spec):
    model = ArmModel.from_spec(spec, 0)
    q = np.array([model.upper[0], 0.3, 0.2])
    jac = model.jacobian(q, model.hand)[:2]
    error = jac @ np.array([0.1, 0.05, -0.05])
    assert np.linalg.pinv(jac) @ error @ np.eye(3)[0] > 0, "the free step would push the shoulder past its limit"
    dq = dls_rates(jac, error, q, model)
    assert dq[0] == 0.0
    assert np.linalg.norm(jac @ dq - error) < 0.2 * np.linalg.norm(error)


# -- the preset's invariants ---------------------------------------------------------------------------


def _jitter_corners(position, angle, jitter):
    for sx, sy, sa in itertools.product((-1, 1), repeat=3):
        yield np.array(position) + np.array([sx * jitter.x, sy * jitter.y]), angle + sa * jitter.angle


def test_target_is_out_of_bare_reach(spec):
    t = spec.target
    half = t.size / 2
    spread = np.array([t.jitter.x + half, t.jitter.y + half])
    lo, hi = np.array(t.position) - spread, np.array(t.position) + spread
    for arm in spec.arms:
        nearest = np.clip(arm.base, lo, hi)
        assert np.linalg.norm(nearest - arm.base) > arm.reach, arm.name
        assert np.linalg.norm(np.array(t.position) - arm.base) - half > arm.reach, arm.name


def test_tools_are_within_reach_of_their_arms(spec):
    plan = t_tool_subtasks(spec)
    grabs = {step.b.split(".")[0]: (step.a.split(".")[0], step.b) for _, steps in plan[:2] for step in steps}
    for tool in spec.tools:
        arm = spec.arm(grabs[tool.name][0])
        frac = tool.magnets[int(grabs[tool.name][1].split(".")[1])]
        for centre, angle in _jitter_corners(tool.position, tool.angle, tool.jitter):
            magnet = centre + frac * tool.length * np.array([math.cos(angle), math.sin(angle)])
            assert np.linalg.norm(magnet - arm.base) < arm.reach - 0.1, (tool.name, magnet)


# -- plans ---------------------------------------------------------------------------------------------


def test_t_plan_is_made_of_the_worlds_macro_steps(spec, world):
    plan = t_tool_plan(spec)
    assert all(step in world.macro_steps for step in plan)
    assert [name for name, _ in t_tool_subtasks(spec)] == list(T_SUBTASKS)
    assert plan[2] == MacroStep(PAIR, "stem.0", "crossbar.1")
    assert plan[-2:] == [MacroStep(RELEASE, "right"), MacroStep(GOAL)]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_oracle_solves_seeded_layouts(world, spec, seed):
    world.reset(np.random.default_rng(seed))
    result = run_plan(world, t_tool_subtasks(spec), max_steps=300)
    assert result.success, result
    assert world.target_in_goal()
    assert ("crossbar.1", "stem.0") in world.connections()


def test_each_subtask_succeeds_in_order(world, spec):
    world.reset(np.random.default_rng(7))
    oracle = Oracle(world)
    expected = [
        {("crossbar.0", "right.hand")},
        {("crossbar.0", "right.hand"), ("left.hand", "stem.1")},
        {("crossbar.0", "right.hand"), ("left.hand", "stem.1"), ("crossbar.1", "stem.0")},
        {("left.hand", "stem.1"), ("crossbar.1", "stem.0")},
    ]
    for (name, steps), welds in zip(t_tool_subtasks(spec), expected, strict=True):
        for step in steps:
            ok, n = run_macro_step(world, step, 300, oracle)
            assert ok, (name, step.label)
            assert n < 300
        assert set(world.connections()) == welds, name
    assert world.target_in_goal()


def test_macro_step_continues_from_a_restored_state(world, spec):
    """The manager restarts workers from saved end states: the oracle must pick up from any state."""
    world.reset(np.random.default_rng(3))
    oracle = Oracle(world)
    plan = t_tool_plan(spec)
    assert run_macro_step(world, plan[0], 300, oracle)[0]
    saved = world.get_state()
    world.reset(np.random.default_rng(4))
    world.set_state(saved)
    oracle.reset()
    assert run_macro_step(world, plan[1], 300, oracle)[0]


def test_act_gives_valid_commands_for_every_macro_step(world):
    world.reset(np.random.default_rng(5))
    start = world.get_state()
    oracle = Oracle(world)
    for step in world.macro_steps:
        world.set_state(start)
        oracle.reset()
        for _ in range(3):
            cmd = oracle.act(step)
            assert cmd.shape == (world.n_joints,)
            assert np.all(np.isfinite(cmd)) and np.all(np.abs(cmd) <= 1.0)
            world.step(cmd)


def test_release_takes_no_control_step(world, spec):
    world.reset(np.random.default_rng(0))
    assert run_macro_step(world, t_tool_plan(spec)[0], 300)[0]
    assert run_macro_step(world, MacroStep(RELEASE, "right"), 300) == (True, 0)
    assert world.held_by("right") is None


def test_single_stick_plan_uses_one_tool(spec):
    for tool in ("stem", "crossbar"):
        groups = single_stick_plan(spec, tool)
        steps = [s for _, g in groups for s in g]
        assert steps[-1] == MacroStep(GOAL)
        assert all(tool in s.b for s in steps if s.kind == PAIR)


@pytest.mark.slow
def test_t_plan_solves_95_of_100_layouts(spec):
    world = World(spec)
    oracle = Oracle(world)
    wins = 0
    for i in range(100):
        world.reset(np.random.default_rng(i))
        wins += run_plan(world, t_tool_subtasks(spec), 300, oracle).success
    assert wins >= 95
