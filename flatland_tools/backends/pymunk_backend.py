"""The 2D top-down backend: a pymunk (Chipmunk) space compiled from a `SceneSpec`.

Engine choices, all internal to this file:

* Units are metres, so ``collision_slop`` is scaled down from its 0.1 default (10 cm!).
* Top-down friction: each free body is tied to a static body by a PivotJoint and a GearJoint with
  ``max_bias = 0`` and finite ``max_force`` (Coulomb-like drag).
* Arms: links joined by PivotJoints, each joint driven by a SimpleMotor and bounded by a
  RotaryLimitJoint. The shoulder link collides with nothing, the others with walls only.
* Magnets: sensor discs that report contacts through a collision handler; the `World` decides
  which contacts weld. A weld is a PivotJoint at the two magnets' midpoint (a short lever on
  both bodies: a pivot at the far body's centre let a hand weld yield ~7 mm) plus a GearJoint
  at the bodies' relative angle, both correcting their error quickly (``weld_error_bias``).
* Speed: 6 substeps of 1/60 s at 40 solver iterations (see `PymunkOptions`); the space is stepped
  and the motors are set through Chipmunk's C functions (pymunk's Python wrappers cost ~2 us a
  call: a third of a substep), reads are one batched call per control step.
* Pymunk cannot save its constraints' warm-start impulses, so `set_state` rebuilds the space from
  the spec and `get_state` re-seats the space from the state it returns (see PITFALLS.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk
import pymunk.batch
from pymunk._chipmunk import ffi as _ffi
from pymunk._chipmunk import lib as _cp

from flatland_tools.backends.base import (
    BackendState,
    Pair,
    check_commands,
    initial_state,
    pair,
    relative_pose,
    reseated_snapshot,
    validate_state,
)
from flatland_tools.spec import layout
from flatland_tools.spec.scene import SceneSpec

WALL, LINK, TOOL, TARGET, MAGNET = 1, 2, 4, 8, 16
MAGNET_TYPE = 7


@dataclass(frozen=True)
class PymunkOptions:
    """Numerics of the 2D engine (units: metres, seconds).

    The defaults are the fewest substeps and iterations that keep the scene's physics right, as
    tests/backends/test_speed_settings.py checks (the settings measured: docs/experiments.md).
    """

    substeps: int = 6
    """Physics steps per control step (time step = control_dt / substeps)."""
    iterations: int = 40
    """Chipmunk solver iterations per physics step."""
    collision_slop: float = 0.001
    """Allowed overlap, metres."""
    collision_bias: float = 0.0017970074436457143
    """Fraction of a contact's overlap left uncorrected after one second (Chipmunk's
    ``collision_bias``; its default corrects ~10% of the overlap a 1/60 s step)."""
    wall_depth: float = 0.25
    """How far the walls' collision boxes reach outward from the arena's edges, metres (at least the
    spec's ``wall_thickness``)."""
    weld_error_bias: float = 1e-20
    """Fraction of a weld's position and angle error left uncorrected after one second (Chipmunk's
    ``error_bias``; its default 0.0018 corrects ~10% a 1/60 s step, this ~54%)."""

    def validate(self) -> None:
        """Raise ValueError on a value out of range."""
        for name in ("substeps", "iterations"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        for name in ("collision_slop", "wall_depth"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("weld_error_bias", "collision_bias"):
            if not 0 <= getattr(self, name) < 1:
                raise ValueError(f"{name} must be in [0, 1), got {getattr(self, name)!r}")


class PymunkBackend:
    """A `Backend` on pymunk 7."""

    name = "pymunk"

    def __init__(self, spec: SceneSpec, options: PymunkOptions | None = None) -> None:
        self.spec = spec
        self.options = options or PymunkOptions()
        self.options.validate()
        self._bodies_info = layout.bodies(spec)
        self._magnets = layout.magnets(spec)
        self._n_joints = 3 * len(spec.arms)
        self._dt = spec.physics.control_dt / self.options.substeps
        index = layout.body_index(spec)
        links = [index[f"{arm.name}.link{i}"] for arm in spec.arms for i in range(3)]
        # flat indices into `_read`'s rows of (angle, x, y, vx, vy, omega): joint angle = child's angle
        # minus its parent's, joint rate = child's omega minus its parent's; the parent of a shoulder
        # is the static world (the zero row appended after the bodies)
        n_bodies = len(layout.bodies(spec))
        parents = [n_bodies if i % 3 == 0 else links[i - 1] for i in range(len(links))]
        self._joint_child = np.array([6 * r for r in links] + [6 * r + 5 for r in links])
        self._joint_parent = np.array([6 * r for r in parents] + [6 * r + 5 for r in parents])
        self._pose_index = np.array([[6 * r + 1, 6 * r + 2, 6 * r] for r in range(n_bodies)])
        self._max_speed = np.repeat([arm.max_speed for arm in spec.arms], 3)
        fields = (
            pymunk.batch.BodyFields.ANGLE
            | pymunk.batch.BodyFields.POSITION
            | pymunk.batch.BodyFields.VELOCITY
            | pymunk.batch.BodyFields.ANGULAR_VELOCITY
        )
        self._batch = pymunk.batch.Buffer()
        self._batch_floats, self._batch_ints = self._batch._float_arr, self._batch._int_arr
        self._batch_data = _ffi.new("pmBatchedData *")
        self._batch_data.fields = fields.value
        self._batch_data.floatArray = self._batch._float_arr
        self._batch_data.intArray = self._batch._int_arr
        self._batch_iterator = _ffi.addressof(_cp, "pmSpaceBodyGetIteratorFuncBatched")
        self._closed = False
        self.set_state(initial_state(spec, None))

    # -- building -------------------------------------------------------------------------------

    def _build(self) -> None:
        spec, opts = self.spec, self.options
        space = pymunk.Space()
        space.iterations = opts.iterations
        space.collision_slop = opts.collision_slop
        space.collision_bias = opts.collision_bias
        space.gravity = (0.0, 0.0)
        self._space = space
        self._add_walls()
        self._bodies: list[pymunk.Body] = []
        for info in self._bodies_info:
            moment = pymunk.moment_for_box(info.mass, (info.length, info.width))
            body = pymunk.Body(info.mass, moment)
            space.add(body)
            self._bodies.append(body)
        index = layout.body_index(spec)
        self._body_of = {info.name: self._bodies[i] for i, info in enumerate(self._bodies_info)}
        for info in self._bodies_info:
            self._add_body_shapes(info, self._body_of[info.name])
        self._add_table_friction()
        self._motors: list[pymunk.SimpleMotor] = []
        for arm in spec.arms:
            self._add_arm_joints(arm, [self._bodies[index[f"{arm.name}.link{i}"]] for i in range(3)])
        self._motor_ptrs = [motor._constraint for motor in self._motors]  # Chipmunk's own, for `apply_action`
        self._shape_magnet: dict[pymunk.Shape, str] = {}
        self._add_magnet_sensors()
        self._touching: set[Pair] = set()
        self._touched: set[Pair] = set()
        space.on_collision(
            MAGNET_TYPE,
            MAGNET_TYPE,
            begin=_record_begin,
            separate=_record_separate,
            data=(self._shape_magnet, self._touching, self._touched),
        )
        self._welds: dict[Pair, tuple[pymunk.Constraint, pymunk.Constraint]] = {}
        self._weld_poses: dict[Pair, tuple[float, float, float]] = {}
        self._connections: tuple[Pair, ...] = ()

    def _add_walls(self) -> None:
        """Four static boxes whose inner faces are the arena's edges, ``wall_depth`` deep outward (the
        drawn walls are ``wall_thickness``): a body pushed into a thin wall by a 50 N m arm can cross
        its centre line within a substep and be pushed out on the far side; a deep box pushes back."""
        w, h = self.spec.arena.width, self.spec.arena.height
        d = max(self.options.wall_depth, self.spec.arena.wall_thickness)
        static = self._space.static_body
        for x0, y0, x1, y1 in ((-d, -d, w + d, 0.0), (-d, h, w + d, h + d), (-d, 0.0, 0.0, h), (w, 0.0, w + d, h)):
            box = pymunk.Poly(static, [(x0, y0), (x1, y0), (x1, y1), (x0, y1)])
            box.filter = pymunk.ShapeFilter(categories=WALL, mask=LINK | TOOL | TARGET)
            box.friction = 0.2
            self._space.add(box)

    def _add_body_shapes(self, info: layout.BodyInfo, body: pymunk.Body) -> None:
        if info.kind == "link":
            shoulder = info.name.endswith("link0")
            mask = 0 if shoulder else WALL
            category = 0 if shoulder else LINK
        elif info.kind == "tool":
            category, mask = TOOL, WALL | TARGET
        else:
            category, mask = TARGET, WALL | TOOL
        box = pymunk.Poly.create_box(body, (info.length, info.width))
        box.filter = pymunk.ShapeFilter(categories=category, mask=mask)
        box.friction = 0.5
        self._space.add(box)
        if info.kind == "tool":  # solid magnet discs, so the T's ends push the target too
            for site in self._magnets:
                if site.body == info.name:
                    disc = pymunk.Circle(body, self.spec.magnets.radius, (site.offset, 0.0))
                    disc.filter = box.filter
                    disc.friction = 0.5
                    self._space.add(disc)

    def _add_table_friction(self) -> None:
        mu, g = self.spec.physics.table_friction, self.spec.physics.gravity
        static = self._space.static_body
        for info, body in zip(self._bodies_info, self._bodies, strict=True):
            if info.kind == "link":
                continue  # links are held by their motors
            mu_body = self.spec.target.friction if info.kind == "target" else mu
            force = mu_body * info.mass * g
            lever = info.length / 2 if info.kind == "target" else info.length / 3
            pivot = pymunk.PivotJoint(static, body, (0.0, 0.0), (0.0, 0.0))
            gear = pymunk.GearJoint(static, body, 0.0, 1.0)
            for joint, limit in ((pivot, force), (gear, force * lever)):
                joint.max_bias = 0.0
                joint.max_force = limit
                self._space.add(joint)

    def _add_arm_joints(self, arm, links: list[pymunk.Body]) -> None:
        """Pivots, then joint limits, then motors, each from shoulder to wrist: Chipmunk solves
        constraints in the order they were added, and this order tracks the commanded joint rates
        best at few iterations (docs/experiments.md)."""
        static = self._space.static_body
        parents = [static, links[0], links[1]]
        pivots, limits, motors = [], [], []
        for i, (parent, child) in enumerate(zip(parents, links, strict=True)):
            length = arm.link_lengths[i]
            anchor_parent = arm.base if i == 0 else (arm.link_lengths[i - 1] / 2, 0.0)
            pivot = pymunk.PivotJoint(parent, child, anchor_parent, (-length / 2, 0.0))
            pivot.collide_bodies = False
            pivots.append(pivot)
            limits.append(pymunk.RotaryLimitJoint(parent, child, arm.joint_lower[i], arm.joint_upper[i]))
            motor = pymunk.SimpleMotor(parent, child, 0.0)
            motor.max_force = arm.max_torque
            motors.append(motor)
        self._space.add(*pivots, *limits, *motors)
        self._motors.extend(motors)

    def _add_magnet_sensors(self) -> None:
        groups = {name: i + 1 for i, name in enumerate(sorted({m.owner for m in self._magnets}))}
        for site in self._magnets:
            disc = pymunk.Circle(self._body_of[site.body], self.spec.magnets.radius, (site.offset, 0.0))
            disc.sensor = True
            disc.collision_type = MAGNET_TYPE
            disc.filter = pymunk.ShapeFilter(group=groups[site.owner], categories=MAGNET, mask=MAGNET)
            self._space.add(disc)
            self._shape_magnet[disc] = site.name

    # -- state ----------------------------------------------------------------------------------

    def get_state(self) -> BackendState:
        return reseated_snapshot(self, self._commands, self._weld_poses)

    def set_state(self, state: BackendState) -> None:
        validate_state(state, len(self._bodies_info), self._n_joints)
        self._build()
        for body, pose, vel in zip(self._bodies, state.poses, state.velocities, strict=True):
            body.position = (float(pose[0]), float(pose[1]))
            body.angle = float(pose[2])
            body.velocity = (float(vel[0]), float(vel[1]))
            body.angular_velocity = float(vel[2])
        for key in state.connections:
            self._weld(key, state.weld_poses[key])
        self._time = float(state.time)
        self._commands = np.zeros(self._n_joints)
        self.apply_action(state.commands)
        self._read()

    def _read(self) -> None:
        """Cache every body's (angle, x, y, vx, vy, omega) in one batched call, plus a zero row, and
        the poses as (x, y, angle) rows. Each read makes new arrays: earlier reads stay as they were.

        Chipmunk lists the dynamic bodies in the order they were added, then the static body. This is
        `pymunk.batch.get_space_bodies` with its per-call setup done once in `_build`.
        """
        floats = self._batch_floats
        floats.num = self._batch_ints.num = 0
        _cp.cpSpaceEachBody(self._space._space, self._batch_iterator, self._batch_data)
        n = 6 * len(self._bodies)
        raw = np.empty(n + 6)
        raw[:n] = np.frombuffer(_ffi.buffer(floats.arr, 8 * n), dtype=np.float64)
        raw[n:] = 0.0
        self._raw = raw
        self._poses = raw.take(self._pose_index)

    # -- control --------------------------------------------------------------------------------

    def apply_action(self, commands: np.ndarray) -> None:
        cmd = check_commands(commands, self._n_joints)
        self._commands = cmd
        set_rate = _cp.cpSimpleMotorSetRate  # what `SimpleMotor.rate = ...` calls, without the wrapper
        for motor, rate in zip(self._motor_ptrs, (-cmd * self._max_speed).tolist(), strict=True):
            set_rate(motor, rate)  # Chipmunk drives b.w - a.w to -rate

    def step(self) -> None:
        """Advance one control step: ``substeps`` calls of Chipmunk's ``cpSpaceStep``.

        pymunk's `Space.step` adds only bookkeeping that this backend never needs during a step
        (deferred adds and removals from callbacks, post-step callbacks, a check of the masses that
        the spec has validated already)."""
        self._touched.clear()
        self._touched.update(self._touching)
        space_step, space, dt = _cp.cpSpaceStep, self._space._space, self._dt
        for _ in range(self.options.substeps):
            space_step(space, dt)
        self._time += self.spec.physics.control_dt
        self._read()

    @property
    def time(self) -> float:
        return self._time

    # -- reads ----------------------------------------------------------------------------------

    def body_poses(self) -> np.ndarray:
        """Poses as of the last step, (n_bodies, 3); a new array after every step (do not modify)."""
        return self._poses

    def body_velocities(self) -> np.ndarray:
        return self._raw.reshape(-1, 6)[:-1, 3:6].copy()

    def joint_states(self) -> tuple[np.ndarray, np.ndarray]:
        raw = self._raw  # flat rows of (angle, x, y, vx, vy, omega); the parent of a shoulder is the zero row
        joints = raw.take(self._joint_child) - raw.take(self._joint_parent)
        return joints[: self._n_joints], joints[self._n_joints :]

    def magnet_contacts(self) -> set[Pair]:
        return self._touched | self._touching

    # -- magnets --------------------------------------------------------------------------------

    def connect(self, a: str, b: str) -> None:
        key = pair(a, b)
        if key in self._welds:
            return
        sites = {m.name: m for m in self._magnets}
        if a not in sites or b not in sites:
            raise KeyError(f"unknown magnet in {key}; magnets are {sorted(sites)}")
        poses = self.body_poses()
        index = layout.body_index(self.spec)
        body_a, body_b = sites[key[0]].body, sites[key[1]].body
        self._weld(key, relative_pose(poses[index[body_a]], poses[index[body_b]]))

    def _weld(self, key: Pair, rel: tuple[float, float, float]) -> None:
        """Weld the bodies of magnets `key` so that b sits at `rel` (x, y, angle) in a's frame."""
        sites = {m.name: m for m in self._magnets}
        site_a, site_b = sites[key[0]], sites[key[1]]
        body_a, body_b = self._body_of[site_a.body], self._body_of[site_b.body]
        anchor_a, anchor_b = weld_anchors(rel, site_a.offset, site_b.offset)
        pivot = pymunk.PivotJoint(body_a, body_b, anchor_a, anchor_b)
        gear = pymunk.GearJoint(body_a, body_b, rel[2], 1.0)
        for joint in (pivot, gear):
            joint.collide_bodies = False
            joint.error_bias = self.options.weld_error_bias
        self._space.add(pivot, gear)
        self._welds[key] = (pivot, gear)
        self._weld_poses[key] = rel
        self._connections = tuple(sorted(self._welds))

    def disconnect(self, a: str, b: str) -> None:
        key = pair(a, b)
        joints = self._welds.pop(key, None)
        if joints is not None:
            self._space.remove(*joints)
            del self._weld_poses[key]
            self._connections = tuple(sorted(self._welds))

    def connections(self) -> tuple[Pair, ...]:
        return self._connections

    def render_native(self, width: int, height: int) -> np.ndarray:
        raise NotImplementedError("the pymunk backend has no native camera; use camera='schematic'")

    def close(self) -> None:
        self._closed = True
        self._welds.clear()


def weld_anchors(
    rel: tuple[float, float, float], offset_a: float, offset_b: float
) -> tuple[tuple[float, float], tuple[float, float]]:
    """The weld pivot: the midpoint of the two magnet centres, in a's frame and in b's frame (metres),
    for b at `rel` (x, y, angle) in a's frame and magnets at `offset_a` / `offset_b` along each body's x."""
    c, s = math.cos(rel[2]), math.sin(rel[2])
    mid_x, mid_y = (offset_a + rel[0] + c * offset_b) / 2, (rel[1] + s * offset_b) / 2
    dx, dy = mid_x - rel[0], mid_y - rel[1]
    return (mid_x, mid_y), (c * dx + s * dy, -s * dx + c * dy)


# Collision callbacks are module-level functions over per-space data (no bound methods: a space
# rebuilt by set_state must not reach back into bookkeeping that belongs to a newer space).
def _record_begin(arbiter: pymunk.Arbiter, space: pymunk.Space, data: tuple) -> None:
    names, touching, touched = data
    a, b = arbiter.shapes
    key = pair(names[a], names[b])
    touching.add(key)
    touched.add(key)


def _record_separate(arbiter: pymunk.Arbiter, space: pymunk.Space, data: tuple) -> None:
    names, touching, _ = data
    a, b = arbiter.shapes
    touching.discard(pair(names[a], names[b]))
