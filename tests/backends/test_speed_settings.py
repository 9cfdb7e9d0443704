"""The 2D backend's fast numerics keep the physics right: a hand at the joint-rate cap cannot
tunnel through a magnet, random actions never push a body through a wall, the fast engine calls
equal pymunk's own, and a held tool's weld stays put while the arm moves (see `PymunkOptions`)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatland_tools.backends import initial_state, make_backend
from flatland_tools.backends.pymunk_backend import PymunkOptions, weld_anchors
from flatland_tools.spec import Layout, nominal_layout, paper_t_tool
from flatland_tools.spec.kinematics import hand_position
from flatland_tools.world import World, WorldState

SPEC = paper_t_tool()
OLD = {"substeps": 12, "iterations": 20}  # the settings before issue 19
SETTINGS = [pytest.param({}, id="defaults"), pytest.param(OLD, id="old-12x20")]


def stem_on_hand_path(t_pass: float, lateral: float) -> Layout:
    """The stem with its first magnet where the left hand passes at `t_pass` seconds when every left
    joint turns at the rate cap (+1), shifted `lateral` metres across the path; the stem points
    away from the path so that only that magnet meets the hand."""
    arm = SPEC.arms[0]
    q0, rate = np.asarray(arm.initial_angles), arm.max_speed
    here, ahead = (hand_position(arm, q0 + rate * t) for t in (t_pass, t_pass + 1e-3))
    along = (ahead - here) / np.linalg.norm(ahead - here)
    normal = np.array([-along[1], along[0]])  # left of the motion: away from the arm's base here
    magnet = here + lateral * normal
    tool = SPEC.tools[0]
    angle = math.atan2(normal[1], normal[0])
    centre = magnet - tool.magnets[0] * tool.length * np.array([math.cos(angle), math.sin(angle)])
    poses = dict(nominal_layout(SPEC).poses)
    poses[tool.name] = (float(centre[0]), float(centre[1]), angle)
    return Layout(poses)


@pytest.mark.parametrize("options", SETTINGS)
@pytest.mark.parametrize("phase", [0.0, 0.25, 0.5, 0.75])
@pytest.mark.parametrize("across", [0.0, 0.5, -0.5, 0.85, -0.85])
def test_a_hand_at_the_rate_cap_cannot_tunnel_through_a_magnet(options: dict, phase: float, across: float) -> None:
    """The hand moves ~1.8 m/s (3 cm a 1/60 s substep, 4 cm = the touch distance); whatever the
    sub-substep phase and the offset across its path (in touch distances), the pair welds."""
    world = World(SPEC, "pymunk", **options)
    dt = SPEC.physics.control_dt / (options.get("substeps") or PymunkOptions().substeps)
    t_pass = 0.15 + phase * dt
    world.set_state(WorldState(initial_state(SPEC, stem_on_hand_path(t_pass, across * 2 * SPEC.magnets.radius))))
    assert world.connections() == ()
    made = []
    for _ in range(4):
        made += world.step(np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0]))
    assert ("left.hand", "stem.0") in made
    world.close()


def test_random_actions_keep_every_body_inside_the_arena() -> None:
    """Stiff 50 N m arms, a closed arm-tool-arm chain and tools pressed on walls: 6,000 random
    control steps raise no `PhysicsError` (at 6 x 10-30 one came every ~20,000)."""
    world = World(SPEC, "pymunk")
    rng = np.random.default_rng(3)
    for _ in range(3):
        world.reset(rng)
        for _ in range(2000):
            world.step(rng.uniform(-1.0, 1.0, 6))
    world.close()


def test_direct_engine_calls_equal_pymunks_own() -> None:
    """`step` and `apply_action` call Chipmunk directly: the same trajectory as `Space.step` and
    `SimpleMotor.rate`, bit for bit."""
    fast, slow = make_backend("pymunk", SPEC), make_backend("pymunk", SPEC)
    rng = np.random.default_rng(0)
    for _ in range(30):
        cmd = rng.uniform(-1.0, 1.0, 6)
        fast.apply_action(cmd)
        fast.step()
        for motor, rate in zip(slow._motors, -cmd * slow._max_speed, strict=True):
            motor.rate = float(rate)
        for _ in range(slow.options.substeps):
            slow._space.step(slow._dt)
        slow._time += SPEC.physics.control_dt
        slow._read()
    assert np.array_equal(fast.body_poses(), slow.body_poses())
    assert np.array_equal(fast.body_velocities(), slow.body_velocities())


def test_reads_are_fresh_arrays_each_step() -> None:
    """Cached reads: a pose array taken before a step does not change with it."""
    backend = make_backend("pymunk", SPEC)
    before = backend.body_poses()
    backend.apply_action(np.ones(6))
    backend.step()
    assert before is not backend.body_poses()
    assert not np.array_equal(before, backend.body_poses())
    angles, _ = backend.joint_states()
    angles += 1.0
    assert not np.array_equal(angles, backend.joint_states()[0])


def test_weld_anchors_meet_at_the_magnets_midpoint() -> None:
    rel = (0.3, -0.1, 0.7)  # b's pose in a's frame
    off_a, off_b = 0.075, -0.175
    anchor_a, anchor_b = weld_anchors(rel, off_a, off_b)
    c, s = math.cos(rel[2]), math.sin(rel[2])
    magnet_b = np.array(rel[:2]) + off_b * np.array([c, s])
    assert np.allclose(anchor_a, (np.array([off_a, 0.0]) + magnet_b) / 2)
    in_a = np.array(rel[:2]) + np.array([[c, -s], [s, c]]) @ np.array(anchor_b)
    assert np.allclose(in_a, anchor_a)


@pytest.mark.parametrize("bad", [{"substeps": 0}, {"iterations": 0}, {"weld_error_bias": 1.0}, {"wall_depth": -1.0}])
def test_options_are_validated(bad: dict) -> None:
    with pytest.raises(ValueError):
        make_backend("pymunk", SPEC, **bad)


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning", "ignore:invalid value:RuntimeWarning")
@pytest.mark.parametrize("dtype", [np.float64, np.float32, np.float16])
def test_the_fast_command_check_equals_the_full_one(dtype: type) -> None:
    """`check_commands`' fast path (a float array of the right shape) clips like the full check,
    leaves the caller's array as it was, and still rejects NaN and inf."""
    backend = make_backend("pymunk", SPEC)
    big = np.finfo(dtype).max
    for cmd in (np.array([3.0, -2.0, 0.5, -0.5, 1.0, -1.0], dtype), np.array([big, big, 0, 0, 0, 0], dtype)):
        given = cmd.copy()
        backend.apply_action(cmd)
        assert np.array_equal(backend.get_state().commands, np.clip(cmd.astype(np.float64), -1.0, 1.0))
        assert np.array_equal(cmd, given)
    for bad in (np.array([np.nan, 0, 0, 0, 0, 0], dtype), np.array([np.inf, -np.inf, 0, 0, 0, 0], dtype)):
        with pytest.raises(ValueError):
            backend.apply_action(bad)
    with pytest.raises(ValueError, match="shape"):
        backend.apply_action(np.zeros(5, dtype))
