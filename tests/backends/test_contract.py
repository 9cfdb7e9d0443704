"""The backend contract, checked on every backend: names, time, control, magnets, snapshots,
determinism, memory, and parity between the engines for the same state."""

from __future__ import annotations

import gc
import math
import os
import pickle

import numpy as np
import pytest

from flatland_tools.backends import BACKENDS, BackendState, initial_state, make_backend
from flatland_tools.backends.base import check_state, relative_pose
from flatland_tools.spec import Layout, nominal_layout, paper_t_tool, sample_layout, single_stick
from flatland_tools.spec import layout as scene_layout
from flatland_tools.spec.kinematics import hand_position, link_poses
from flatland_tools.spec.scene import SceneSpec
from flatland_tools.world import World, WorldState

SPEC = paper_t_tool()
# a motion of the left arm that keeps a tool held at its hand clear of walls and of the right hand
SWING = [(1.0, -1.0, 1.0)] * 10 + [(-1.0, 1.0, -1.0)] * 10 + [(0.5, 0.5, -0.5)] * 10


@pytest.fixture(params=BACKENDS)
def backend_name(request: pytest.FixtureRequest) -> str:
    return request.param


def left_arm(commands: tuple[float, float, float], n_arms: int = 2) -> np.ndarray:
    """Joint commands moving the first arm only."""
    return np.concatenate([commands, np.zeros(3 * (n_arms - 1))])


def held_layout(spec: SceneSpec, turn: float = 2.2) -> Layout:
    """The first tool placed with its first magnet on the first arm's hand (at its initial angles),
    pointing `turn` radians away from the hand link."""
    arm, tool = spec.arms[0], spec.tools[0]
    hand = hand_position(arm, np.asarray(arm.initial_angles))
    angle = float(sum(arm.initial_angles)) + turn
    offset = tool.magnets[0] * tool.length
    centre = hand - offset * np.array([math.cos(angle), math.sin(angle)])
    poses = dict(nominal_layout(spec).poses)
    poses[tool.name] = (float(centre[0]), float(centre[1]), angle)
    return Layout(poses)


def world_at(spec: SceneSpec, backend: str, start: Layout | None = None) -> World:
    world = World(spec, backend)
    world.set_state(WorldState(initial_state(spec, start)))
    return world


def wrap(angle: np.ndarray) -> np.ndarray:
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def random_consistent_state(spec: SceneSpec, rng: np.random.Generator) -> BackendState:
    """A random layout with random joint angles (inside the limits) and rates; the link poses and
    velocities agree with them (velocities by central differences of the forward kinematics)."""
    state = initial_state(spec, sample_layout(spec, rng))
    index = scene_layout.body_index(spec)
    h = 1e-6  # seconds
    for a, arm in enumerate(spec.arms):
        q = rng.uniform(arm.joint_lower, arm.joint_upper)
        qd = rng.uniform(-arm.max_speed, arm.max_speed, size=3)
        state.joint_angles[3 * a : 3 * a + 3] = q
        state.joint_velocities[3 * a : 3 * a + 3] = qd
        rates = (link_poses(arm, q + h * qd) - link_poses(arm, q - h * qd)) / (2 * h)
        for i, (row, rate) in enumerate(zip(link_poses(arm, q), rates, strict=True)):
            state.poses[index[f"{arm.name}.link{i}"]] = row
            state.velocities[index[f"{arm.name}.link{i}"]] = rate
    return state


# -- names, shapes, time --------------------------------------------------------------------------


def test_reads_follow_the_spec_layout(backend_name: str) -> None:
    backend = make_backend(backend_name, SPEC)
    bodies = scene_layout.bodies(SPEC)
    assert backend.name == backend_name
    assert backend.body_poses().shape == (len(bodies), 3)
    assert backend.body_velocities().shape == (len(bodies), 3)
    angles, rates = backend.joint_states()
    assert angles.shape == rates.shape == (3 * len(SPEC.arms),)
    expected = initial_state(SPEC, None)
    np.testing.assert_allclose(backend.body_poses(), expected.poses, atol=1e-9)
    np.testing.assert_allclose(angles, expected.joint_angles, atol=1e-12)
    backend.close()


def test_connect_takes_magnet_names_from_the_spec(backend_name: str) -> None:
    backend = make_backend(backend_name, SPEC)
    a, b = scene_layout.compatible_pairs(SPEC)[0]
    backend.connect(b, a)  # either order
    assert backend.connections() == ((a, b),)
    assert backend.get_state().connections == ((a, b),)
    backend.disconnect(a, b)
    assert backend.connections() == ()
    with pytest.raises(KeyError):
        backend.connect("left.hand", "no_such.magnet")
    backend.close()


def test_time_advances_by_control_dt(backend_name: str) -> None:
    backend = make_backend(backend_name, SPEC)
    for n in range(1, 6):
        backend.step()
        assert backend.time == pytest.approx(n * SPEC.physics.control_dt, abs=1e-12)
    state = backend.get_state()
    backend.set_state(initial_state(SPEC, None))
    assert backend.time == 0.0
    backend.set_state(state)
    assert backend.time == state.time
    backend.close()


@pytest.mark.parametrize("joint", range(6))
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_commanded_joint_moves_at_max_speed(backend_name: str, joint: int, sign: float) -> None:
    backend = make_backend(backend_name, SPEC)
    before = backend.joint_states()[0]
    commands = np.zeros(6)
    commands[joint] = sign
    backend.apply_action(commands)
    for _ in range(2):
        backend.step()
    angles, rates = backend.joint_states()
    speed = SPEC.arms[joint // 3].max_speed
    moved = angles - before
    # pymunk's motor drives the rate from the first substep on, but positions move from the second
    # (Chipmunk integrates positions before it solves velocities): one substep less of motion
    substep = SPEC.physics.control_dt / backend.options.substeps if backend_name == "pymunk" else 0.0
    assert moved[joint] == pytest.approx(sign * speed * (2 * SPEC.physics.control_dt - substep), rel=0.05)
    assert rates[joint] == pytest.approx(sign * speed, rel=0.02)
    others = np.delete(moved, joint)
    assert np.all(np.abs(others) < 0.02)
    backend.close()


def test_commands_are_validated(backend_name: str) -> None:
    backend = make_backend(backend_name, SPEC)
    with pytest.raises(ValueError):
        backend.apply_action(np.zeros(5))
    with pytest.raises(ValueError):
        backend.apply_action(np.full(6, np.nan))
    backend.apply_action(np.full(6, 3.0))  # clipped to 1
    assert np.array_equal(backend.get_state().commands, np.ones(6))
    backend.close()


# -- magnets ----------------------------------------------------------------------------------------


def test_one_contact_makes_one_rigid_connection(backend_name: str) -> None:
    world = world_at(SPEC, backend_name, held_layout(SPEC))
    made = world.step(np.zeros(6))
    key = ("left.hand", "stem.0")
    assert made == [key]
    assert world.connections() == (key,)
    assert key in world.backend.magnet_contacts()
    assert world.held_by("left") == "stem"

    index = world.body_index
    hand, stem = index["left.link2"], index["stem"]
    start = np.array(relative_pose(world.body_poses()[hand], world.body_poses()[stem]))
    drift = 0.0
    for commands in SWING:
        assert world.step(left_arm(commands)) == []
        rel = np.array(relative_pose(world.body_poses()[hand], world.body_poses()[stem]))
        drift = max(drift, float(np.hypot(*(rel - start)[:2])))
        assert abs(wrap(rel[2] - start[2])) < 0.01
    assert drift < 0.005  # metres, over 30 steps of motion
    assert world.connections() == (key,)
    world.close()


def test_release_drops_the_tool_and_blocks_an_instant_reweld(backend_name: str) -> None:
    world = world_at(SPEC, backend_name, held_layout(SPEC))
    world.step(np.zeros(6))
    assert world.release("left") == [("left.hand", "stem.0")]
    assert world.connections() == ()
    assert world.held_by("left") is None
    for _ in range(3):  # the hand still touches the magnet: the pair stays blocked
        assert world.step(np.zeros(6)) == []
    assert world.backend.connections() == ()
    world.close()


def test_far_magnets_make_no_contact(backend_name: str) -> None:
    world = world_at(SPEC, backend_name)
    for _ in range(3):
        assert world.step(np.zeros(6)) == []
    assert world.backend.magnet_contacts() == set()
    world.close()


# -- snapshots and determinism ----------------------------------------------------------------------


def random_world_state(world: World, rng: np.random.Generator) -> WorldState:
    """Drive `world` from a random start (half of them with a tool held) with random commands."""
    start = held_layout(SPEC, turn=float(rng.uniform(1.8, 2.6))) if rng.random() < 0.5 else sample_layout(SPEC, rng)
    world.set_state(WorldState(initial_state(SPEC, start)))
    for _ in range(int(rng.integers(1, 12))):
        world.step(rng.uniform(-1.0, 1.0, size=6))
    return world.get_state()


def continue_for(world: World, commands: np.ndarray) -> BackendState:
    for c in commands:
        world.step(c)
    return world.backend.get_state()


def check_round_trips(backend_name: str, n_states: int, seed: int) -> None:
    """Continuing after get_state() == after set_state() in the same world == in another world."""
    rng = np.random.default_rng(seed)
    world, other = World(SPEC, backend_name), World(SPEC, backend_name)
    welded = 0
    for _ in range(n_states):
        snapshot = random_world_state(world, rng)
        welded += bool(snapshot.backend.connections)
        commands = rng.uniform(-1.0, 1.0, size=(6, 6))
        live = continue_for(world, commands)  # continues from the re-seated live world
        world.set_state(snapshot)
        restored = continue_for(world, commands)
        other.set_state(snapshot)
        elsewhere = continue_for(other, commands)
        assert live.equals(restored)
        assert live.equals(elsewhere)
    assert welded >= n_states // 4  # the check covered welds too
    world.close()
    other.close()


def test_continuing_after_get_state_equals_continuing_after_set_state(backend_name: str) -> None:
    check_round_trips(backend_name, n_states=20, seed=7)


@pytest.mark.slow
def test_round_trips_over_many_states(backend_name: str) -> None:
    check_round_trips(backend_name, n_states=100, seed=8)


def test_snapshot_is_plain_data(backend_name: str) -> None:
    world = world_at(SPEC, backend_name, held_layout(SPEC))
    world.step(np.zeros(6))
    state = world.get_state()
    clone = pickle.loads(pickle.dumps(state))
    assert clone.backend.equals(state.backend)
    key = ("left.hand", "stem.0")
    assert state.backend.connections == (key,)
    index = world.body_index
    expected = relative_pose(state.backend.poses[index["left.link2"]], state.backend.poses[index["stem"]])
    np.testing.assert_allclose(state.backend.weld_poses[key], expected, atol=2e-3)
    world.close()


def test_two_fresh_builds_are_identical(backend_name: str) -> None:
    rng = np.random.default_rng(3)
    start = held_layout(SPEC)
    commands = rng.uniform(-1.0, 1.0, size=(25, 6))
    states = []
    for _ in range(2):
        world = world_at(SPEC, backend_name, start)
        states.append(continue_for(world, commands))
        world.close()
    assert states[0].equals(states[1])


def rss_bytes() -> int:
    """Resident memory after a full garbage collection (cycles from rebuilt worlds wait for gen 2)."""
    gc.collect()
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="needs /proc (Linux)")
def test_resets_do_not_grow_memory(backend_name: str) -> None:
    backend = make_backend(backend_name, SPEC)
    rng = np.random.default_rng(0)
    states = [initial_state(SPEC, sample_layout(SPEC, rng)) for _ in range(10)]
    for state in states * 20:  # warm up allocators
        backend.set_state(state)
    before = rss_bytes()
    for i in range(2000):
        backend.set_state(states[i % 10])
        if i % 10 == 0:
            backend.step()
        if i % 100 == 0:
            gc.collect()  # a rebuilt pymunk space is freed by the cycle collector, not at once
    assert rss_bytes() < 1.05 * before
    backend.close()


# -- parity between engines ---------------------------------------------------------------------------


@pytest.mark.skipif(len(BACKENDS) < 2, reason="needs two backends")
def test_engines_agree_on_a_state() -> None:
    rng = np.random.default_rng(11)
    worlds = [World(SPEC, name) for name in BACKENDS]
    for _ in range(10):
        state = random_consistent_state(SPEC, rng)
        reads = []
        for world in worlds:
            world.set_state(WorldState(state.copy()))
            angles, rates = world.backend.joint_states()
            reads.append((world.body_poses(), angles, rates, world.salient_positions()))
            np.testing.assert_allclose(world.backend.body_velocities(), state.velocities, atol=1e-6)
        (poses0, angles0, rates0, salient0), (poses1, angles1, rates1, salient1) = reads
        np.testing.assert_allclose(poses0[:, :2], poses1[:, :2], atol=1e-6)
        np.testing.assert_allclose(wrap(poses0[:, 2] - poses1[:, 2]), 0.0, atol=1e-6)
        np.testing.assert_allclose(angles0, angles1, atol=1e-6)
        np.testing.assert_allclose(rates0, rates1, atol=1e-6)
        np.testing.assert_allclose(salient0, salient1, atol=1e-6)
    for world in worlds:
        world.close()


# -- other scenes, camera -----------------------------------------------------------------------------


def test_a_non_paper_scene_builds_and_steps(backend_name: str) -> None:
    spec = single_stick()
    world = World(spec, backend_name)
    world.reset(np.random.default_rng(0))
    for _ in range(5):
        world.step(np.random.default_rng(1).uniform(-1, 1, size=3))
    assert np.all(np.isfinite(world.body_poses()))
    assert world.time == pytest.approx(0.5)
    held = world_at(spec, backend_name, held_layout(spec))
    assert held.step(np.zeros(3)) == [("arm.hand", "stick.0")]
    world.close()
    held.close()


def test_render_native(backend_name: str) -> None:
    backend = make_backend(backend_name, SPEC)
    if backend_name == "pymunk":
        with pytest.raises(NotImplementedError):
            backend.render_native(84, 84)
        return
    for width, height in ((84, 84), (360, 200)):
        image = backend.render_native(width, height)
        assert image.shape == (height, width, 3)
        assert image.dtype == np.uint8
    colours = {tuple(int(v) for v in c) for c in image.reshape(-1, 3)}
    r = SPEC.render
    assert {r.background, r.wall, r.arm, r.tool, r.target, r.magnet, r.goal} <= colours
    backend.close()


# -- states on the way in ------------------------------------------------------------------------------


def test_states_the_engines_make_pass_the_state_check(backend_name: str) -> None:
    """`check_state` (what `World.set_state` runs first) accepts every state a backend produces."""
    rng = np.random.default_rng(5)
    world = world_at(SPEC, backend_name, held_layout(SPEC))
    for i in range(60):
        if i % 20 == 0:
            world.set_state(WorldState(random_consistent_state(SPEC, rng)))
        world.step(rng.uniform(-1, 1, 6))
        check_state(world.get_state().backend, SPEC)
    world.close()
