"""The 2D top-down backend: a pymunk (Chipmunk) space compiled from a `SceneSpec`.

Engine choices, all internal to this file:

* Units are metres, so ``collision_slop`` is scaled down from its 0.1 default (10 cm!).
* Top-down friction: each free body is tied to a static body by a PivotJoint and a GearJoint with
  ``max_bias = 0`` and finite ``max_force`` (Coulomb-like drag).
* Arms: links joined by PivotJoints, each joint driven by a SimpleMotor and bounded by a
  RotaryLimitJoint. The shoulder link collides with nothing, the others with walls only.
* Magnets: sensor discs that report contacts through a collision handler; the `World` decides
  which contacts weld. A weld is a PivotJoint plus a GearJoint at the bodies' relative pose.
* Pymunk cannot save its constraints' warm-start impulses, so `set_state` rebuilds the space from
  the spec and `get_state` re-seats the space from the state it returns (see PITFALLS.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymunk
import pymunk.batch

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
    """Numerics of the 2D engine."""

    substeps: int = 12
    """Physics steps per control step."""
    iterations: int = 20
    """Chipmunk solver iterations."""
    collision_slop: float = 0.001
    """Allowed overlap, metres."""


class PymunkBackend:
    """A `Backend` on pymunk 7."""

    name = "pymunk"

    def __init__(self, spec: SceneSpec, options: PymunkOptions | None = None) -> None:
        self.spec = spec
        self.options = options or PymunkOptions()
        if not isinstance(self.options.substeps, int) or self.options.substeps < 1:
            raise ValueError(f"substeps must be a positive integer, got {self.options.substeps!r}")
        self._bodies_info = layout.bodies(spec)
        self._magnets = layout.magnets(spec)
        self._n_joints = 3 * len(spec.arms)
        self._dt = spec.physics.control_dt / self.options.substeps
        index = layout.body_index(spec)
        links = [index[f"{arm.name}.link{i}"] for arm in spec.arms for i in range(3)]
        self._link_rows = np.array(links, dtype=int)
        # parent of each link; the shoulder's parent is the static world (a zero row appended below)
        n_bodies = len(layout.bodies(spec))
        self._parent_rows = np.array([n_bodies if i % 3 == 0 else links[i - 1] for i in range(len(links))], dtype=int)
        self._max_speed = np.repeat([arm.max_speed for arm in spec.arms], 3)
        self._batch = pymunk.batch.Buffer()
        self._batch_fields = (
            pymunk.batch.BodyFields.ANGLE
            | pymunk.batch.BodyFields.POSITION
            | pymunk.batch.BodyFields.VELOCITY
            | pymunk.batch.BodyFields.ANGULAR_VELOCITY
        )
        self._closed = False
        self.set_state(initial_state(spec, None))

    # -- building -------------------------------------------------------------------------------

    def _build(self) -> None:
        spec, opts = self.spec, self.options
        space = pymunk.Space()
        space.iterations = opts.iterations
        space.collision_slop = opts.collision_slop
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
        w, h, t = self.spec.arena.width, self.spec.arena.height, self.spec.arena.wall_thickness
        r = t / 2
        static = self._space.static_body
        corners = [(-r, -r), (w + r, -r), (w + r, h + r), (-r, h + r)]
        for a, b in zip(corners, corners[1:] + corners[:1], strict=True):
            seg = pymunk.Segment(static, a, b, r)
            seg.filter = pymunk.ShapeFilter(categories=WALL, mask=LINK | TOOL | TARGET)
            seg.friction = 0.2
            self._space.add(seg)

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
        static = self._space.static_body
        parents = [static, links[0], links[1]]
        for i, (parent, child) in enumerate(zip(parents, links, strict=True)):
            length = arm.link_lengths[i]
            anchor_parent = arm.base if i == 0 else (arm.link_lengths[i - 1] / 2, 0.0)
            pivot = pymunk.PivotJoint(parent, child, anchor_parent, (-length / 2, 0.0))
            pivot.collide_bodies = False
            limit = pymunk.RotaryLimitJoint(parent, child, arm.joint_lower[i], arm.joint_upper[i])
            motor = pymunk.SimpleMotor(parent, child, 0.0)
            motor.max_force = arm.max_torque
            self._space.add(pivot, limit, motor)
            self._motors.append(motor)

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
        """Cache every body's (angle, x, y, vx, vy, omega) in one batched call, plus a zero row.

        Chipmunk lists the dynamic bodies in the order they were added, then the static body.
        """
        self._batch.clear()
        pymunk.batch.get_space_bodies(self._space, self._batch_fields, self._batch)
        raw = np.frombuffer(self._batch.float_buf(), dtype=np.float64).reshape(-1, 6)
        n = len(self._bodies)
        self._raw = np.zeros((n + 1, 6))
        self._raw[:n] = raw[:n]

    # -- control --------------------------------------------------------------------------------

    def apply_action(self, commands: np.ndarray) -> None:
        cmd = check_commands(commands, self._n_joints)
        self._commands = cmd
        for motor, rate in zip(self._motors, (-cmd * self._max_speed).tolist(), strict=True):
            motor.rate = rate  # Chipmunk drives b.w - a.w to -rate

    def step(self) -> None:
        self._touched.clear()
        self._touched.update(self._touching)
        for _ in range(self.options.substeps):
            self._space.step(self._dt)
        self._time += self.spec.physics.control_dt
        self._read()

    @property
    def time(self) -> float:
        return self._time

    # -- reads ----------------------------------------------------------------------------------

    def body_poses(self) -> np.ndarray:
        return self._raw[:-1, [1, 2, 0]]

    def body_velocities(self) -> np.ndarray:
        return self._raw[:-1, 3:6].copy()

    def joint_states(self) -> tuple[np.ndarray, np.ndarray]:
        child, parent = self._raw[self._link_rows], self._raw[self._parent_rows]
        return child[:, 0] - parent[:, 0], child[:, 5] - parent[:, 5]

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
        sites = {m.name: m for m in self._magnets}
        body_a, body_b = self._body_of[sites[key[0]].body], self._body_of[sites[key[1]].body]
        pivot = pymunk.PivotJoint(body_a, body_b, (rel[0], rel[1]), (0.0, 0.0))
        gear = pymunk.GearJoint(body_a, body_b, rel[2], 1.0)
        pivot.collide_bodies = gear.collide_bodies = False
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
