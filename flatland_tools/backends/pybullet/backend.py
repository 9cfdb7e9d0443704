"""The 3D backend: a PyBullet world on a table, compiled from a `SceneSpec`.

`PybulletBackend` holds the world's state and runs it (state, control, stepping); its parts live in
sibling modules: `options` (`PybulletOptions`), `client` (the client, collision
groups), the mixins `scene` (building), `reads` (planar reads), `magnets`
(contacts, welds) and `camera` (rendering), and the shape helpers in `shapes`.

Engine choices, all internal to these modules:

* One DIRECT client per backend (GUI only on request and when a display exists); every call goes
  through `_Client`, which binds that client's ``physicsClientId``.
* The table is the plane ``z = 0`` under gravity. Tools (square cross-section, height = width) and
  the target cube rest on it and slide with Coulomb friction: each stands on four small spheres
  ("feet") placed so the top-down friction torque matches the 2D backend's, with anchored friction
  and raised moments of inertia about the horizontal axes (so they stay flat: no rocking, no creep,
  no spin while sliding). Bullet combines friction as the product of both bodies'
  ``lateralFriction``; these are chosen so that every pair gets its coefficient (tool-table and
  target-table from the spec, tool-target and walls from the options, as in the 2D backend).
  Tool magnets are solid vertical cylinders a little shorter than the tool: the T's ends push the
  target but never touch the table.
* Each arm is a fixed-base multibody with three revolute joints about ``+z`` (so it stays planar),
  driven by velocity motors (target = command x ``max_speed``, force = ``max_torque``: the joint
  rates track the commands) and bounded by the spec's joint limits. The arm plane floats above the
  tallest free body, so the links (which collide with walls only; the shoulder with nothing) pass
  over tools and target, and the top-down camera sees the arm on top. Hand magnets have no shape.
* Planar state: a pose is the centre of mass's (x, y) and yaw. `set_state` seats every free body
  flat on the table at rest height and the arm joints at their angles (link poses follow by forward
  kinematics), so a snapshot holds everything the planar contract carries.
* Magnets: contacts are computed from poses (planar distance of magnet centres < 2 radii), sampled
  every ``magnet_check_every`` substeps with a swept (linear) closest-approach test in between;
  the `World` decides which contacts weld. A weld is a JOINT_FIXED constraint between the two
  bodies' centres of mass at their planar relative pose (and their seated height difference);
  joint error reduction is raised to ``joint_erp`` so a loaded weld yields < 1 mm.
* Bullet keeps solver warm starts and contact caches that no API can save or restore, so
  `set_state` resets the simulation and rebuilds the world from the spec (``resetSimulation``
  frees every shape; nothing leaks; ~2 ms), and `get_state` re-seats the live world from the state
  it returns (see PITFALLS.md). Sleeping is disabled and overlapping pairs are sorted
  (``deterministicOverlappingPairs``), so equal states continue bit-identically.
* Camera: TinyRenderer, straight down, flat colours from ``spec.render``. Magnets are drawn as discs
  on visual-only marker bodies that follow them; the table and goal band are painted where no body
  is seen. Neither touches the physics.
"""

from __future__ import annotations

import contextlib
from typing import Any

import numpy as np
import pybullet as p

from flatland_tools.backends.base import (
    BackendState,
    Pair,
    check_commands,
    initial_state,
    reseated_snapshot,
    validate_state,
)
from flatland_tools.backends.pybullet import shapes
from flatland_tools.backends.pybullet.camera import CameraMixin
from flatland_tools.backends.pybullet.client import LINK, NO_ROTATION, TABLE, TARGET, TOOL, WALL, _Client
from flatland_tools.backends.pybullet.magnets import MagnetsMixin
from flatland_tools.backends.pybullet.options import PybulletOptions
from flatland_tools.backends.pybullet.reads import ReadsMixin
from flatland_tools.backends.pybullet.scene import SceneMixin
from flatland_tools.spec import layout
from flatland_tools.spec.scene import SceneSpec

__all__ = ["LINK", "NO_ROTATION", "TABLE", "TARGET", "TOOL", "WALL", "PybulletBackend", "PybulletOptions"]


def gui_camera(spec: SceneSpec) -> dict[str, Any]:
    """The GUI window's camera (``resetDebugVisualizerCamera`` arguments; metres, degrees): from
    behind the arms' bases, 55 degrees down onto the middle of the table, the whole arena in view."""
    arena = spec.arena
    return {
        "cameraDistance": 0.7 * max(arena.width, arena.height),
        "cameraYaw": 0.0,
        "cameraPitch": -55.0,
        "cameraTargetPosition": [arena.width / 2, arena.height / 2, 0.0],
    }


class PybulletBackend(SceneMixin, ReadsMixin, MagnetsMixin, CameraMixin):
    """A `Backend` on PyBullet (Bullet 3, Featherstone multibodies)."""

    name = "pybullet"

    def __init__(self, spec: SceneSpec, options: PybulletOptions | None = None) -> None:
        self.spec = spec
        self.options = options or PybulletOptions()
        self.options.validate()
        self._bodies_info = layout.bodies(spec)
        self._body_index = layout.body_index(spec)
        self._magnets = layout.magnets(spec)
        self._sites = {m.name: m for m in self._magnets}
        self._n_joints = 3 * len(spec.arms)
        self._dt = spec.physics.control_dt / self.options.substeps
        self._free = [info for info in self._bodies_info if info.kind != "link"]
        self._free_rows = np.array([self._body_index[info.name] for info in self._free], dtype=int)
        self._link_lengths = np.array([arm.link_lengths for arm in spec.arms], dtype=float)  # (n_arms, 3)
        self._arm_bases = np.array([arm.base for arm in spec.arms], dtype=float)  # (n_arms, 2)
        self._heights = self._seat_heights()
        self._arm_z = self._arm_plane_height()
        self._magnet_geometry()
        self._mu = self._lateral_frictions()
        self._closed = False
        self._camera: tuple[list[float], list[float]] | None = None
        self._floors: dict[tuple[int, int], np.ndarray] = {}
        self._p = _Client(self.options.gui)
        self.set_state(initial_state(spec, None))
        if self._p.gui:
            self._aim_gui_camera()

    # -- state ----------------------------------------------------------------------------------

    def get_state(self) -> BackendState:
        return reseated_snapshot(self, self._commands, self._weld_poses)

    def set_state(self, state: BackendState) -> None:
        """Rebuild the world and seat it in `state` (link poses follow from the joint angles)."""
        validate_state(state, len(self._bodies_info), self._n_joints)
        if self._closed:
            raise RuntimeError("this backend is closed")
        self._build()
        c = self._p
        for a, body in enumerate(self._arm_ids):
            for i in range(3):
                j = 3 * a + i
                c.resetJointState(body, i, float(state.joint_angles[j]), float(state.joint_velocities[j]))
        for info, body, row in zip(self._free, self._free_ids, self._free_rows, strict=True):
            x, y, yaw = (float(v) for v in state.poses[row])
            vx, vy, w = (float(v) for v in state.velocities[row])
            c.resetBasePositionAndOrientation(body, (x, y, self._heights[info.name]), shapes.yaw_quaternion(yaw))
            c.resetBaseVelocity(body, (vx, vy, 0.0), (0.0, 0.0, w))
        self._read()
        for key in state.connections:
            self._weld(key, state.weld_poses[key])
        self._time = float(state.time)
        self._commands = np.zeros(self._n_joints)
        self.apply_action(state.commands)
        self._touching = self._touching_now(self._pair_gaps(self._magnet_positions(self._poses)))
        self._touched: set[Pair] = set()

    # -- control --------------------------------------------------------------------------------

    def apply_action(self, commands: np.ndarray) -> None:
        cmd = check_commands(commands, self._n_joints)
        self._commands = cmd
        for a, (arm, body) in enumerate(zip(self.spec.arms, self._arm_ids, strict=True)):
            self._p.setJointMotorControlArray(
                body,
                [0, 1, 2],
                p.VELOCITY_CONTROL,
                targetVelocities=[float(v) * arm.max_speed for v in cmd[3 * a : 3 * a + 3]],
                forces=[arm.max_torque * self.options.motor_force_scale] * 3,
            )

    def step(self) -> None:
        """Advance one control step in ``substeps`` fixed physics steps, sampling the magnets."""
        step_sim, sample = self._p.stepSimulation, self._sample
        every, substeps = self.options.magnet_check_every, self.options.substeps
        configs = [self._config]
        for k in range(1, substeps):
            step_sim()
            if k % every == 0:
                configs.append(sample())
        step_sim()
        configs.append(self._sample())
        poses = self._poses_of(np.array(configs))
        self._seat_reads(configs[-1], poses[-1])
        gaps = self._pair_gaps(self._magnet_positions(poses))
        self._touched = self._touching | self._swept_contacts(gaps)
        self._touching = self._touching_now(gaps[-1])
        self._time += self.spec.physics.control_dt
        if self._p.gui:
            self._place_markers()  # keep the window's magnet discs on their bodies

    @property
    def time(self) -> float:
        return self._time

    # -- the GUI window (PybulletOptions(gui=True)) ---------------------------------------------

    def _aim_gui_camera(self) -> None:
        """Hide the GUI's side panels and point its camera at the table (`gui_camera`)."""
        self._p.configureDebugVisualizer(p.COV_ENABLE_GUI, 0)
        self._p.resetDebugVisualizerCamera(**gui_camera(self.spec))

    def gui_open(self) -> bool:
        """Whether the GUI window is open (False in DIRECT mode, or once the user closed it)."""
        return self._p.gui and not self._closed and bool(p.isConnected(physicsClientId=self._p.id))

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._p.disconnect()
            self._welds.clear()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # at interpreter shutdown pybullet may be gone already
            self.close()
