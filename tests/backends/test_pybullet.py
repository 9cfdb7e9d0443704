"""PyBullet-specific behaviour: physical tuning, collision filtering, magnet sweeps, camera, options."""

from __future__ import annotations

import gc
import math
import os

import numpy as np
import pytest

pytest.importorskip("pybullet")

from flatland_tools.backends import initial_state, make_backend
from flatland_tools.backends.base import relative_pose
from flatland_tools.backends.pybullet.backend import PybulletBackend, PybulletOptions
from flatland_tools.spec import Layout, nominal_layout, paper_t_tool
from flatland_tools.spec import layout as scene_layout
from flatland_tools.spec.kinematics import hand_position

SPEC = paper_t_tool()
INDEX = scene_layout.body_index(SPEC)
STEM, CROSSBAR, TARGET = INDEX["stem"], INDEX["crossbar"], INDEX["target"]


@pytest.fixture
def backend() -> PybulletBackend:
    b = make_backend("pybullet", SPEC)
    yield b
    b.close()


def run(backend: PybulletBackend, steps: int, commands: np.ndarray | None = None) -> None:
    if commands is not None:
        backend.apply_action(commands)
    for _ in range(steps):
        backend.step()


def test_free_bodies_rest_still(backend: PybulletBackend) -> None:
    before = backend.body_poses()
    run(backend, 50)
    moved = backend.body_poses() - before
    assert np.abs(moved[:, :2]).max() < 1e-4  # metres in 5 s
    assert np.abs(moved[:, 2]).max() < 1e-3  # radians


@pytest.mark.parametrize("row", [STEM, CROSSBAR, TARGET])
@pytest.mark.parametrize("direction", [(1.0, 0.0), (0.0, -1.0), (math.sqrt(0.5), math.sqrt(0.5))])
def test_a_pushed_body_slides_and_stops(backend: PybulletBackend, row: int, direction: tuple[float, float]) -> None:
    speed = 0.5
    state = initial_state(SPEC, None)
    state.velocities[row, :2] = np.multiply(direction, speed)
    backend.set_state(state)
    run(backend, 10)
    mu = SPEC.target.friction if row == TARGET else SPEC.physics.table_friction
    expected = speed**2 / (2 * mu * SPEC.physics.gravity)  # Coulomb friction: v^2 / (2 mu g)
    travelled = np.linalg.norm(backend.body_poses()[row, :2] - state.poses[row, :2])
    assert travelled == pytest.approx(expected, rel=0.1)
    assert np.abs(backend.body_velocities()[row]).max() < 1e-3
    assert abs(backend.body_poses()[row, 2] - state.poses[row, 2]) < 0.01  # no spin from sliding straight


def test_joint_limits_hold(backend: PybulletBackend) -> None:
    run(backend, 20, np.array([1.0, 0.0, 0.0, -1.0, 0.0, 0.0]))
    angles = backend.joint_states()[0]
    assert angles[0] == pytest.approx(SPEC.arms[0].joint_upper[0], abs=2e-3)
    assert angles[3] == pytest.approx(SPEC.arms[1].joint_lower[0], abs=2e-3)


def test_links_pass_over_tools_and_target(backend: PybulletBackend) -> None:
    """Links collide with walls only: a tool and the target under a sweeping arm stay put."""
    arm = SPEC.arms[0]
    q = np.asarray(arm.initial_angles)
    hand = hand_position(arm, q)
    poses = dict(nominal_layout(SPEC).poses)
    poses["stem"] = (float(hand[0]) - 0.25, float(hand[1]) + 0.05, math.pi / 2)
    poses["target"] = (float(hand[0]) - 0.15, float(hand[1]), 0.0)
    backend.set_state(initial_state(SPEC, Layout(poses)))
    before = backend.body_poses()
    run(backend, 8, np.array([1.0, 0.5, 0.5, 0.0, 0.0, 0.0]))
    after = backend.body_poses()
    assert np.abs(after[[STEM, TARGET]] - before[[STEM, TARGET]]).max() < 1e-4


def test_a_tool_pushes_the_target(backend: PybulletBackend) -> None:
    poses = dict(nominal_layout(SPEC).poses)
    x, y, _ = poses["target"]
    poses["stem"] = (x - 0.3, y, 0.0)  # end-on, 0.085 m from the target's face
    state = initial_state(SPEC, Layout(poses))
    state.velocities[STEM, 0] = 1.0
    backend.set_state(state)
    run(backend, 10)
    assert backend.body_poses()[TARGET, 0] > x + 0.003  # momentum shared: ~5 mm
    assert np.abs(backend.body_velocities()[[STEM, TARGET]]).max() < 1e-3


def test_walls_hold_the_target(backend: PybulletBackend) -> None:
    state = initial_state(SPEC, None)
    state.velocities[TARGET, 1] = 2.0  # straight at the top wall
    backend.set_state(state)
    run(backend, 10)
    assert backend.body_poses()[TARGET, 1] <= SPEC.arena.height - SPEC.target.size / 2 + 2e-3


def test_a_fast_hand_passing_a_magnet_is_seen_between_samples() -> None:
    """With samples only at the ends of the step, the swept test still sees the hand fly past."""
    backend = make_backend("pybullet", SPEC, magnet_check_every=PybulletOptions().substeps)
    arm = SPEC.arms[0]
    q0 = np.asarray(arm.initial_angles)
    state = initial_state(SPEC, None)
    state.joint_velocities[0] = arm.max_speed  # already turning: the hand sweeps an arc
    state.commands[0] = 1.0
    middle = q0 + np.array([arm.max_speed * SPEC.physics.control_dt / 2, 0.0, 0.0])
    hand = hand_position(arm, middle)
    poses = dict(nominal_layout(SPEC).poses)
    poses["stem"] = (float(hand[0]) - SPEC.tools[0].length / 2, float(hand[1]) + 1e-3, 0.0)  # stem.1 on the arc
    state.poses[STEM] = poses["stem"]
    backend.set_state(state)
    start = backend._magnet_positions(backend.body_poses())
    backend.step()
    end = backend._magnet_positions(backend.body_poses())
    hand_i, stem1 = scene_layout.magnet_index(SPEC)["left.hand"], scene_layout.magnet_index(SPEC)["stem.1"]
    reach = 2 * SPEC.magnets.radius
    assert np.linalg.norm(start[hand_i] - start[stem1]) > reach
    assert np.linalg.norm(end[hand_i] - end[stem1]) > reach
    assert ("left.hand", "stem.1") in backend.magnet_contacts()
    backend.close()


def test_weld_survives_a_snapshot(backend: PybulletBackend) -> None:
    key = ("crossbar.1", "stem.1")
    backend.connect(*key)
    state = backend.get_state()
    assert state.connections == (key,)
    assert state.weld_poses[key] == pytest.approx(relative_pose(state.poses[CROSSBAR], state.poses[STEM]))
    backend.set_state(initial_state(SPEC, None))
    assert backend.connections() == ()
    backend.set_state(state)
    assert backend.connections() == (key,)
    run(backend, 5, np.ones(6))  # the welded pair moves as one (here: not at all)
    now = backend.body_poses()
    assert relative_pose(now[CROSSBAR], now[STEM]) == pytest.approx(state.weld_poses[key], abs=1e-4)


def test_rendering_does_not_touch_the_physics() -> None:
    rng = np.random.default_rng(5)
    commands = rng.uniform(-1, 1, size=(15, 6))
    states = []
    for render in (False, True):
        b = make_backend("pybullet", SPEC)
        for c in commands:
            b.apply_action(c)
            b.step()
            if render:
                b.render_native(32, 32)
        states.append(b.get_state())
        b.close()
    assert states[0].equals(states[1])


def test_render_colours_and_layout(backend: PybulletBackend) -> None:
    image = backend.render_native(360, 200)
    r = SPEC.render
    assert tuple(image[0, 0]) == r.wall  # the outer wall rectangle fills the frame
    assert tuple(image[-1, 180]) == r.wall
    t = SPEC.arena.wall_thickness
    x, y, _ = nominal_layout(SPEC).poses["target"]
    col = int((x + t) / (SPEC.arena.width + 2 * t) * 360)
    row = int((SPEC.arena.height + t - y) / (SPEC.arena.height + 2 * t) * 200)
    assert tuple(image[row, col]) == r.target
    assert tuple(image[190, 30]) == r.goal  # inside the goal band, near the bottom wall
    assert tuple(image[100, 180]) == r.background


def rss_bytes() -> int:
    """Resident memory after a full garbage collection (cycles from rebuilt worlds wait for gen 2)."""
    gc.collect()
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="needs /proc (Linux)")
def test_rendered_resets_do_not_grow_memory(backend: PybulletBackend) -> None:
    state = initial_state(SPEC, None)
    for _ in range(100):
        backend.set_state(state)
        backend.render_native(84, 84)
    before = rss_bytes()
    for _ in range(500):
        backend.set_state(state)
        backend.render_native(84, 84)
    assert rss_bytes() < before + 1_000_000  # bytes (a leak once seen here was 4 KB a frame)


def test_clients_are_independent() -> None:
    a, b = make_backend("pybullet", SPEC), make_backend("pybullet", SPEC)
    a.apply_action(np.ones(6))
    a.step()
    np.testing.assert_allclose(b.body_poses(), initial_state(SPEC, None).poses, atol=1e-12)
    assert not np.allclose(a.joint_states()[0], b.joint_states()[0])
    a.close()
    b.close()


def test_gui_without_a_display_falls_back_to_direct(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.warns(UserWarning, match="no display"):
        b = make_backend("pybullet", SPEC, gui=True)
    b.step()
    b.close()


def test_options_are_checked() -> None:
    with pytest.raises(ValueError, match="substeps"):
        make_backend("pybullet", SPEC, substeps=0)
    with pytest.raises(ValueError, match="weld_max_force"):
        make_backend("pybullet", SPEC, weld_max_force=-1.0)
    with pytest.raises(TypeError, match="bad option"):
        make_backend("pybullet", SPEC, no_such_option=1)


def test_close_twice_and_use_after_close() -> None:
    b = make_backend("pybullet", SPEC)
    b.close()
    b.close()
    with pytest.raises(RuntimeError):
        b.set_state(initial_state(SPEC, None))
