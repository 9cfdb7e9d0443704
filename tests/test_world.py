"""World: macro-steps, the magnet rule, snapshots, reads (on the pymunk backend), and its guards."""

from __future__ import annotations

import numpy as np
import pytest

from flatland_tools.backends.base import insane_bodies
from flatland_tools.macro_steps import GOAL, PAIR, RELEASE, MacroStep, resolve_macro_step
from flatland_tools.spec import Layout, nominal_layout, paper_t_tool
from flatland_tools.world import PhysicsError, StateError, World, WorldClosedError, validate_world_state


@pytest.fixture
def world() -> World:
    w = World(paper_t_tool())
    yield w
    w.close()


def place_tool_on_hand(world: World, tool: str, magnet_fraction: float, arm: str, angle: float = 0.0) -> None:
    """Reset with `tool` positioned so that its magnet at `magnet_fraction` sits on `arm`'s hand."""
    hand = world.salient_position(f"{arm}.hand").copy()
    length = world.spec.tool(tool).length
    poses = dict(nominal_layout(world.spec).poses)
    offset = magnet_fraction * length * np.array([np.cos(angle), np.sin(angle)])
    poses[tool] = (float(hand[0] - offset[0]), float(hand[1] - offset[1]), angle)
    world.reset(Layout(poses))


def test_macro_steps_derived_from_spec(world: World) -> None:
    steps = world.macro_steps
    assert len(steps) == 31
    assert sum(s.kind == PAIR for s in steps) == 28
    assert steps[-3:] == (MacroStep(GOAL), MacroStep(RELEASE, "left"), MacroStep(RELEASE, "right"))
    assert resolve_macro_step(steps, "crossbar.0 -> right.hand") == MacroStep(PAIR, "right.hand", "crossbar.0")
    with pytest.raises(ValueError, match="valid macro-steps"):
        resolve_macro_step(steps, "left.hand -> nose")


def test_contact_welds_and_moves_rigidly(world: World) -> None:
    place_tool_on_hand(world, "stem", -0.5, "left")
    assert world.step(np.zeros(6)) == [("left.hand", "stem.0")]
    assert world.held_by("left") == "stem"
    assert world.success(MacroStep(PAIR, "left.hand", "stem.0"))
    gap = []
    for _ in range(12):  # a free-space move (pressing the tool on a wall bends a weld by mm)
        world.step(np.array([-0.6, 0.5, -0.4, 0, 0, 0]))
        gap.append(np.linalg.norm(world.salient_position("left.hand") - world.salient_position("stem.0")))
    assert max(gap) < 0.001


def test_hand_holds_one_magnet_and_release_blocks_until_apart(world: World) -> None:
    place_tool_on_hand(world, "crossbar", 0.0, "right", angle=np.pi / 2)
    world.step(np.zeros(6))
    assert world.connections() == (("crossbar.1", "right.hand"),)
    world.release("right")
    assert world.connections() == ()
    for _ in range(3):  # still touching: no re-weld
        world.step(np.zeros(6))
    assert world.connections() == ()
    for _ in range(10):  # move the hand away, then back onto the magnet
        world.step(np.array([0, 0, 0, 0.0, 0.0, 1.0]))
    assert world.get_state().blocked == frozenset()
    for _ in range(40):
        world.step(np.array([0, 0, 0, 0.0, 0.0, -1.0]))
        if world.connections():
            break
    assert world.held_by("right") == "crossbar"


def test_same_tool_magnets_never_weld_and_tools_join_once(world: World) -> None:
    spec = world.spec
    poses = dict(nominal_layout(spec).poses)
    # stem's right end on the crossbar's middle magnet
    poses["crossbar"] = (0.8, 0.5, np.pi / 2)
    poses["stem"] = (0.8 - spec.tool("stem").length / 2, 0.5, 0.0)
    world.reset(Layout(poses))
    world.step(np.zeros(6))
    assert world.connections() == (("crossbar.1", "stem.1"),)
    assert MacroStep(PAIR, "stem.0", "stem.1") in world.macro_steps
    assert not world.success(MacroStep(PAIR, "stem.0", "stem.1"))


def test_snapshot_continuation_bit_identical_100_states(world: World) -> None:
    rng = np.random.default_rng(0)
    for trial in range(100):
        if trial % 10 == 0:
            world.reset(rng)
        for _ in range(int(rng.integers(1, 15))):
            world.step(rng.uniform(-1, 1, 6))
        snapshot = world.get_state()
        commands = rng.uniform(-1, 1, (8, 6))
        for c in commands:
            world.step(c)
        after_get = world.get_state()
        world.set_state(snapshot)
        for c in commands:
            world.step(c)
        after_set = world.get_state()
        assert after_get.backend.equals(after_set.backend), f"trial {trial}"
        assert after_get.blocked == after_set.blocked


def test_reads_shapes_and_units(world: World) -> None:
    world.reset(np.random.default_rng(1))
    assert world.proprio().shape == (12,) and world.proprio().dtype == np.float32
    np.testing.assert_allclose(world.proprio()[:6], np.concatenate([a.initial_angles for a in world.spec.arms]))
    assert world.salient_positions().shape == (8, 2)
    assert world.connection_status().shape == (16,)
    assert len(world.abstract_state()) == 17
    assert world.time == 0.0
    world.step(np.zeros(6))
    assert world.time == pytest.approx(0.1)


def test_bad_commands_rejected(world: World) -> None:
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        world.step(np.zeros(5))
    with pytest.raises(ValueError, match="finite"):
        world.step(np.array([np.nan, 0, 0, 0, 0, 0]))
    with pytest.raises(TypeError, match="real numbers"):
        world.step(np.array(["a"] * 6))
    with pytest.raises(ValueError, match="unknown arm"):
        world.release("middle")


def test_unknown_backend_named() -> None:
    with pytest.raises(ValueError, match=r"valid backends are \['pymunk', 'pybullet'\]"):
        World(paper_t_tool(), backend="box2d")


def test_which_macro_steps_could_change_the_abstract_state(world: World) -> None:
    could = world.could_change_abstract_state
    assert could(MacroStep(PAIR, "right.hand", "crossbar.0"))
    for touch_only in (("crossbar.0", "crossbar.1"), ("left.hand", "right.hand"), ("stem.0", "target")):
        assert not could(MacroStep(PAIR, *touch_only))
    assert could(MacroStep(GOAL)) and could(MacroStep(RELEASE, "left"))
    place_tool_on_hand(world, "stem", -0.5, "left")
    world.step(np.zeros(6))  # left.hand holds stem.0
    assert could(MacroStep(PAIR, "left.hand", "stem.0"))  # the weld that exists
    assert not could(MacroStep(PAIR, "left.hand", "crossbar.0"))  # the hand is busy
    assert not could(MacroStep(PAIR, "stem.0", "crossbar.1"))  # stem.0 is busy
    assert could(MacroStep(PAIR, "stem.1", "crossbar.1"))


def test_carried_by_arms_follows_welds(world: World) -> None:
    assert world.carried_by_arms("left.hand") and not world.carried_by_arms("stem.1")
    place_tool_on_hand(world, "stem", -0.5, "left")
    world.step(np.zeros(6))
    assert world.carried_by_arms("stem.1") and not world.carried_by_arms("crossbar.1")
    assert not world.carried_by_arms("target")


# -- guards: the runtime physics check, states on the way in, a closed world ----------------------------


def unstable_scene(control_dt: float = 10.0):
    """The paper's scene with a control step the validation refuses (set behind its back)."""
    spec = paper_t_tool()
    object.__setattr__(spec.physics, "control_dt", control_dt)
    return spec


@pytest.mark.parametrize("backend", ["pymunk", "pybullet"])
def test_blown_up_physics_raises_instead_of_returning_nan(backend: str) -> None:
    world = World(unstable_scene(), backend)
    world.reset(np.random.default_rng(0))
    rng = np.random.default_rng(1)
    with pytest.raises(PhysicsError, match=rf"blew up at t=.* on {backend}: body .* reset the world"):
        for _ in range(400):
            world.step(rng.uniform(-1, 1, 6))
            poses = world.body_poses()  # everything a caller ever sees is finite and inside
            assert np.isfinite(poses).all() and not insane_bodies(world.spec, poses)
    world.close()


def test_an_escaped_body_is_named(world: World) -> None:
    state = world.get_state().backend
    state.poses[world.body_index["stem"], :2] = (3.0, 0.5)  # behind the World's back, past the right wall
    world.backend.set_state(state)
    with pytest.raises(PhysicsError, match=r"body stem at \[3\.0, 0\.5, 0\.0\] is not finite or is outside the arena"):
        world.step(np.zeros(6))


def test_valid_runs_never_trip_the_guard(world: World) -> None:
    rng = np.random.default_rng(2)
    for t in range(300):  # full-speed random commands held 10 steps, as in spec/physical.py
        if t % 10 == 0:
            commands = rng.uniform(-1, 1, 6)
        world.step(commands)


def test_set_state_is_all_or_nothing(world: World) -> None:
    world.step(np.full(6, 0.5))
    before = world.get_state()
    bad = before.copy()
    bad.backend.poses[0, 0] = np.nan
    bad.backend.connections = (("left.hand", "stem.0"),)
    with pytest.raises(StateError, match=r"state\.poses must be finite"):
        world.set_state(bad)
    assert world.get_state().backend.equals(before.backend)
    world.set_state(before)  # a valid state still goes in


def test_reset_checks_a_given_layout(world: World) -> None:
    before = world.get_state()
    poses = dict(nominal_layout(world.spec).poses)
    for bad, field in (({**poses, "moon": (0, 0, 0)}, "moon"), ({**poses, "stem": (1e6, 0.5, 0.0)}, "stem")):
        with pytest.raises(StateError, match=field):
            world.reset(Layout(bad))
        assert world.get_state().backend.equals(before.backend)


def test_validate_world_state_for_checkpoints(world: World) -> None:
    state = world.get_state()
    validate_world_state(state, world.spec)  # a state the world made passes
    state.backend.velocities[3, 0] = 1e9
    with pytest.raises(StateError, match=r"state\.velocities must be at most 50 m/s"):
        validate_world_state(state, world.spec)


@pytest.mark.parametrize("backend", ["pymunk", "pybullet"])
def test_a_closed_world_says_so(backend: str) -> None:
    world = World(paper_t_tool(), backend)
    state = world.get_state()
    world.close()
    world.close()
    for call in (lambda: world.step(np.zeros(6)), world.get_state, lambda: world.set_state(state), world.reset):
        with pytest.raises(WorldClosedError, match=f"this World \\({backend}\\) is closed"):
            call()
