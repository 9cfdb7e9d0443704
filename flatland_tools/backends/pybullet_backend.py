"""The 3D backend: a PyBullet world on a table, compiled from a `SceneSpec`.

Engine choices, all internal to this file (and its shape helpers in `pybullet_shapes`):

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
import functools
import math
import os
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
import pybullet as p

from flatland_tools.backends import pybullet_shapes as shapes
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
from flatland_tools.spec.scene import ArmSpec, SceneSpec

# collision groups (bit masks)
WALL, LINK, TOOL, TARGET, TABLE = 1, 2, 4, 8, 16
NO_ROTATION = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class PybulletOptions:
    """Numerics and physical tuning of the 3D engine (units: seconds, newtons, metres)."""

    substeps: int = 24
    """Physics steps per control step (time step = control_dt / substeps)."""
    iterations: int = 10
    """Solver iterations per physics step."""
    inner_iterations: int = 10
    """Bullet's ``numNonContactInnerIterations``: extra passes over joints and welds per iteration."""
    joint_erp: float = 0.8
    """Error reduction per physics step of welds and joint limits, in (0, 1]: Bullet's default 0.2 lets a
    loaded weld yield ~5 mm / 25 mrad (e.g. a T pressed against the target by 50 N m motors)."""
    gui: bool = False
    """Open Bullet's GUI window (only when a display exists; otherwise DIRECT with a warning)."""
    motor_force_scale: float = 1.0
    """Joint motor force = this x the spec's ``max_torque``."""
    weld_max_force: float = 5000.0
    """Force limit of a magnet weld, newtons (Bullet's default is 500)."""
    tool_target_friction: float = 0.25
    """Friction coefficient between a tool and the target (the 2D backend's is 0.5 x 0.5)."""
    contact_threshold: float = 0.0
    """Free bodies' ``contactProcessingThreshold``, metres: contact points farther apart are not solved
    (Bullet's default 0.02 also solves the magnet discs' near-misses with the table)."""
    wall_friction: float = 0.1
    """Friction coefficient between a wall and a tool or link (the 2D backend's is 0.2 x 0.5)."""
    damping: float = 0.0
    """Linear and angular velocity damping of every body, 1/s."""
    arm_clearance: float = 0.01
    """Gap between the top of the tallest free body and the bottom of the arm links, metres."""
    wall_height: float = 0.0
    """Wall height, metres (0: just above the arm plane)."""
    foot_radius: float = 0.002
    """Radius of the four small spheres a free body stands on, metres (see `_free_body_parts`)."""
    tilt_inertia_scale: float = 3.0
    """Free bodies' moments of inertia about horizontal axes, as multiples of a solid box's: large
    keeps tools and target flat on the table (Bullet's box-on-plane contacts rock and creep otherwise)."""
    magnet_check_every: int = 2
    """Sample magnet positions every this many substeps (swept test in between)."""

    def validate(self) -> None:
        for name in ("substeps", "iterations", "inner_iterations", "magnet_check_every"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        for name in ("motor_force_scale", "weld_max_force", "tilt_inertia_scale"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")
        if not 0 < self.joint_erp <= 1:
            raise ValueError(f"joint_erp must be in (0, 1], got {self.joint_erp!r}")
        for name in (
            "tool_target_friction",
            "wall_friction",
            "damping",
            "arm_clearance",
            "wall_height",
            "contact_threshold",
            "foot_radius",
        ):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")


class _Client:
    """One PyBullet physics client: ``client.f(...)`` calls ``pybullet.f(..., physicsClientId=id)``."""

    def __init__(self, gui: bool) -> None:
        mode = p.DIRECT
        if gui:
            if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
                mode = p.GUI
            else:
                warnings.warn("PybulletOptions(gui=True) but no display: running DIRECT", stacklevel=3)
        self.id: int = p.connect(mode)
        if self.id < 0:
            raise RuntimeError("could not connect to a PyBullet physics server")
        self.gui = mode == p.GUI

    def __getattr__(self, name: str) -> Any:
        fn = functools.partial(getattr(p, name), physicsClientId=self.id)
        setattr(self, name, fn)  # bind once; later lookups skip __getattr__
        return fn


class PybulletBackend:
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

    # -- geometry -------------------------------------------------------------------------------

    def _seat_heights(self) -> dict[str, float]:
        """Height of each free body's centre when it rests on the table, metres."""
        heights = {tool.name: tool.width / 2 for tool in self.spec.tools}
        heights["target"] = self.spec.target.size / 2
        return heights

    def _arm_plane_height(self) -> float:
        """Height of the arm links' centre plane, metres: above the tallest free body."""
        tallest = max(2 * h for h in self._heights.values())
        widest = max(arm.link_width for arm in self.spec.arms)
        return tallest + self.options.arm_clearance + widest / 2

    def body_height(self, name: str) -> float:
        """Seated height of a body's centre of mass above the table, metres."""
        return self._heights.get(name, self._arm_z)

    def _lateral_frictions(self) -> dict[str, float]:
        """Each kind of body's ``lateralFriction``, chosen so that Bullet's products give the pair
        coefficients: tool-table = ``table_friction``, target-table = ``target.friction``, tool-target
        = ``tool_target_friction``, wall-tool and wall-link = ``wall_friction``."""
        tool, target = self.spec.physics.table_friction, self.spec.target.friction
        pair_friction = self.options.tool_target_friction
        table = math.sqrt(tool * target / pair_friction) if tool * target > 0 and pair_friction > 0 else 1.0
        mu = {"table": table, "tool": tool / table, "target": target / table, "link": tool / table}
        mu["wall"] = self.options.wall_friction / mu["tool"] if mu["tool"] > 0 else self.options.wall_friction
        return mu

    def _magnet_geometry(self) -> None:
        """Index arrays for computing every magnet's position from body poses, and the pairs to test."""
        sites = self._magnets
        self._site_rows = np.array([self._body_index[m.body] for m in sites], dtype=int)
        self._site_offsets = np.array([m.offset for m in sites])
        pairs = [
            (i, j) for i in range(len(sites)) for j in range(i + 1, len(sites)) if sites[i].owner != sites[j].owner
        ]
        self._pair_i = np.array([i for i, _ in pairs], dtype=int)
        self._pair_j = np.array([j for _, j in pairs], dtype=int)
        self._pair_keys = [pair(sites[i].name, sites[j].name) for i, j in pairs]

    # -- building -------------------------------------------------------------------------------

    def _build(self) -> None:
        """Reset the simulation and create the whole scene at the spec's rest poses."""
        c = self._p
        c.resetSimulation()
        c.setPhysicsEngineParameter(
            fixedTimeStep=self._dt,
            numSubSteps=0,
            numSolverIterations=self.options.iterations,
            numNonContactInnerIterations=self.options.inner_iterations,
            erp=self.options.joint_erp,
            deterministicOverlappingPairs=1,
        )
        c.setGravity(0.0, 0.0, -self.spec.physics.gravity)
        self._add_table()
        self._add_walls()
        self._arm_ids = [self._add_arm(arm) for arm in self.spec.arms]
        self._free_ids = [self._add_free_body(info) for info in self._free]
        self._welds: dict[Pair, int] = {}
        self._weld_poses: dict[Pair, tuple[float, float, float]] = {}
        self._markers: list[int] = []

    def _static_body(self, collision: int, visual: int, position: tuple[float, float, float]) -> int:
        body = self._p.createMultiBody(
            baseMass=0.0, baseCollisionShapeIndex=collision, baseVisualShapeIndex=visual, basePosition=position
        )
        self._p.changeDynamics(body, -1, restitution=0.0, activationState=p.ACTIVATION_STATE_DISABLE_SLEEPING)
        return body

    def _add_table(self) -> None:
        """The plane z = 0. Its visual is a speck far below the camera's range (without one TinyRenderer
        draws the plane, at ~1 ms a frame); `render_native` paints the table and goal band instead."""
        c = self._p
        speck = c.createVisualShape(p.GEOM_BOX, halfExtents=[1e-3] * 3, visualFramePosition=[0.0, 0.0, -100.0])
        table = self._static_body(c.createCollisionShape(p.GEOM_PLANE), speck, (0.0, 0.0, 0.0))
        c.changeDynamics(table, -1, lateralFriction=self._mu["table"])
        c.setCollisionFilterGroupMask(table, -1, TABLE, TOOL | TARGET)

    def _add_walls(self) -> None:
        """Four static boxes just outside the inner rectangle, one compound body."""
        c, arena = self._p, self.spec.arena
        w, h, t = arena.width, arena.height, arena.wall_thickness
        zh = (self.options.wall_height or self._arm_z + max(a.link_width for a in self.spec.arms)) / 2
        halves = [[w / 2 + t, t / 2, zh], [w / 2 + t, t / 2, zh], [t / 2, h / 2 + t, zh], [t / 2, h / 2 + t, zh]]
        centres = [[w / 2, -t / 2, zh], [w / 2, h + t / 2, zh], [-t / 2, h / 2, zh], [w + t / 2, h / 2, zh]]
        kinds = [p.GEOM_BOX] * 4
        collision = c.createCollisionShapeArray(kinds, halfExtents=halves, collisionFramePositions=centres)
        rgba = [shapes.rgba(self.spec.render.wall)] * 4
        visual = c.createVisualShapeArray(kinds, halfExtents=halves, visualFramePositions=centres, rgbaColors=rgba)
        walls = self._static_body(collision, visual, (0.0, 0.0, 0.0))
        c.changeDynamics(walls, -1, lateralFriction=self._mu["wall"])
        c.setCollisionFilterGroupMask(walls, -1, WALL, LINK | TOOL | TARGET)

    def _add_arm(self, arm: ArmSpec) -> int:
        """A fixed-base multibody at the arm's base; link i's frame sits at joint i, its centre of mass
        at the link's centre; joints rotate about +z."""
        c, colours = self._p, self.spec.render
        lengths, w = arm.link_lengths, arm.link_width
        collisions, visuals = [], []
        for length in lengths:
            half, centre = [length / 2, w / 2, w / 2], [length / 2, 0.0, 0.0]
            collisions.append(c.createCollisionShape(p.GEOM_BOX, halfExtents=half, collisionFramePosition=centre))
            visuals.append(
                c.createVisualShape(
                    p.GEOM_BOX, halfExtents=half, visualFramePosition=centre, rgbaColor=shapes.rgba(colours.arm)
                )
            )
        body = c.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=-1,
            baseVisualShapeIndex=-1,
            basePosition=[arm.base[0], arm.base[1], self._arm_z],
            linkMasses=list(arm.link_masses),
            linkCollisionShapeIndices=collisions,
            linkVisualShapeIndices=visuals,
            linkPositions=[[0.0, 0.0, 0.0], [lengths[0], 0.0, 0.0], [lengths[1], 0.0, 0.0]],
            linkOrientations=[NO_ROTATION] * 3,
            linkInertialFramePositions=[[length / 2, 0.0, 0.0] for length in lengths],
            linkInertialFrameOrientations=[NO_ROTATION] * 3,
            linkParentIndices=[0, 1, 2],
            linkJointTypes=[p.JOINT_REVOLUTE] * 3,
            linkJointAxis=[[0.0, 0.0, 1.0]] * 3,
        )
        for i, (length, mass) in enumerate(zip(lengths, arm.link_masses, strict=True)):
            c.changeDynamics(
                body,
                i,
                lateralFriction=self._mu["link"],
                restitution=0.0,
                linearDamping=self.options.damping,
                angularDamping=self.options.damping,
                jointDamping=0.0,
                localInertiaDiagonal=shapes.box_inertia(mass, length, w, w),
                activationState=p.ACTIVATION_STATE_DISABLE_SLEEPING,
            )
            # a separate call: with damping or activationState in the same call the limits are ignored
            c.changeDynamics(body, i, jointLowerLimit=arm.joint_lower[i], jointUpperLimit=arm.joint_upper[i])
            group, mask = (0, 0) if i == 0 else (LINK, WALL)
            c.setCollisionFilterGroupMask(body, i, group, mask)
        return body

    def _add_free_body(self, info: layout.BodyInfo) -> int:
        """A tool (box + magnet cylinders) or the target (cube), resting on the table at the origin."""
        c, height = self._p, 2 * self._heights[info.name]
        visual, collision = self._free_body_parts(info, height)
        body = c.createMultiBody(
            baseMass=info.mass,
            baseCollisionShapeIndex=c.createCollisionShapeArray(**collision.collision_args()),
            baseVisualShapeIndex=c.createVisualShapeArray(**visual.visual_args()),
            basePosition=[0.0, 0.0, height / 2],
        )
        c.changeDynamics(
            body,
            -1,
            mass=info.mass,  # restated beside localInertiaDiagonal, which may otherwise drop it
            lateralFriction=self._mu[info.kind],
            spinningFriction=0.0,
            rollingFriction=0.0,
            restitution=0.0,
            contactProcessingThreshold=self.options.contact_threshold,
            linearDamping=self.options.damping,
            angularDamping=self.options.damping,
            localInertiaDiagonal=self._free_inertia(info, height),
            activationState=p.ACTIVATION_STATE_DISABLE_SLEEPING,
            frictionAnchor=1,  # anchored friction points: no creep at rest
        )
        group, mask = (TOOL, WALL | TARGET | TABLE) if info.kind == "tool" else (TARGET, WALL | TOOL | TABLE)
        c.setCollisionFilterGroupMask(body, -1, group, mask)
        return body

    def _free_body_parts(self, info: layout.BodyInfo, height: float) -> tuple[shapes.Parts, shapes.Parts]:
        """Visual and collision parts of a free body of the given height, in its centre frame.

        The collision box stops ``foot`` short of the table; four small spheres ("feet") carry the body
        instead, so the table pushes at four fixed points (Bullet's box-on-plane manifold has 1 to 4
        wandering points, which spins a sliding body). The feet sit where the top-down friction torque
        matches the 2D backend's: radius L/3 from the centre for tools, side/2 for the target.
        """
        colours, radius, foot = self.spec.render, self.spec.magnets.radius, self.options.foot_radius
        colour = colours.target if info.kind == "target" else colours.tool
        half = [info.length / 2, info.width / 2, height / 2]
        visual, collision = shapes.Parts(), shapes.Parts()
        visual.box(half, [0.0, 0.0, 0.0], colour)
        collision.box([half[0], half[1], half[2] - foot / 2], [0.0, 0.0, foot / 2], colour)
        if info.kind == "tool":
            feet = [(sx * info.length / 3, sy * info.width / 4) for sx in (-1, 1) for sy in (-1, 1)]
        else:  # at radius side/2 on the diagonals
            d = info.length / (2 * math.sqrt(2))
            feet = [(sx * d, sy * d) for sx in (-1, 1) for sy in (-1, 1)]
        for x, y in feet:
            collision.sphere(foot, [x, y, foot - height / 2], colour)
        for site in self._magnets:
            if site.body == info.name:  # solid discs, a little shorter than the tool: off the table
                collision.cylinder(radius, 0.8 * height, [site.offset, 0.0, 0.0], colours.magnet)
        return visual, collision

    def _free_inertia(self, info: layout.BodyInfo, height: float) -> list[float]:
        """Principal moments of a free body, kg m^2: a solid box's about z; about x and y scaled up by
        ``tilt_inertia_scale`` so the body stays flat on the table (no contact rocking, no creep)."""
        ixx, iyy, izz = shapes.box_inertia(info.mass, info.length, info.width, height)
        scale = self.options.tilt_inertia_scale
        return [ixx * scale, iyy * scale, izz]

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

    # -- reads ----------------------------------------------------------------------------------

    def _sample(self) -> list[float]:
        """The planar configuration: every arm's 3 joint angles, then (x, y, yaw) of each free body."""
        c = self._p
        config = [s[0] for body in self._arm_ids for s in c.getJointStates(body, [0, 1, 2])]
        for body in self._free_ids:
            position, orientation = c.getBasePositionAndOrientation(body)
            config += (position[0], position[1], shapes.yaw(orientation))
        return config

    def _poses_of(self, configs: np.ndarray) -> np.ndarray:
        """Planar poses (K, n_bodies, 3) of K configurations (K, n_config); links by forward kinematics."""
        k, n_arms = len(configs), len(self.spec.arms)
        absolute = np.cumsum(configs[:, : 3 * n_arms].reshape(k, n_arms, 3), axis=2)
        segments = self._link_lengths[None, :, :, None] * np.stack([np.cos(absolute), np.sin(absolute)], axis=3)
        centres = self._arm_bases[None, :, None, :] + np.cumsum(segments, axis=2) - segments / 2
        links = np.concatenate([centres, absolute[..., None]], axis=3).reshape(k, 3 * n_arms, 3)
        return np.concatenate([links, configs[:, 3 * n_arms :].reshape(k, -1, 3)], axis=1)

    def _read(self) -> None:
        """Refresh every cached read (configuration, joint states, poses, velocities) from the engine."""
        config = self._sample()
        self._seat_reads(config, self._poses_of(np.array([config]))[0])

    def _seat_reads(self, config: list[float], poses: np.ndarray) -> None:
        """Cache the current configuration and poses, and read joint rates and body velocities."""
        c, n_arms = self._p, len(self.spec.arms)
        self._config, self._poses = config, poses
        self._angles = np.array(config[: 3 * n_arms])
        self._rates = np.array([s[1] for body in self._arm_ids for s in c.getJointStates(body, [0, 1, 2])])
        velocities = np.empty_like(poses)
        velocities[: 3 * n_arms] = self._link_velocities(poses[: 3 * n_arms], self._rates)
        for body, row in zip(self._free_ids, self._free_rows, strict=True):
            linear, angular = c.getBaseVelocity(body)
            velocities[row] = (linear[0], linear[1], angular[2])
        self._velocities = velocities

    def _link_velocities(self, poses: np.ndarray, rates: np.ndarray) -> np.ndarray:
        """Velocities (vx, vy, omega) of the link centres, (3 n_arms, 3), from their poses and joint rates."""
        n_arms = len(self.spec.arms)
        poses, rates = poses.reshape(n_arms, 3, 3), rates.reshape(n_arms, 3)
        heading = np.stack([np.cos(poses[..., 2]), np.sin(poses[..., 2])], axis=-1)
        joints = poses[..., :2] - 0.5 * self._link_lengths[..., None] * heading  # joint i starts link i
        lever = poses[:, :, None, :2] - joints[:, None, :, :]  # (arm, link i, joint j, xy)
        weights = np.tril(np.ones((3, 3)))[None] * rates[:, None, :]  # joint j moves link i when j <= i
        vx = -np.sum(weights * lever[..., 1], axis=2)
        vy = np.sum(weights * lever[..., 0], axis=2)
        return np.stack([vx, vy, np.cumsum(rates, axis=1)], axis=-1).reshape(3 * n_arms, 3)

    def body_poses(self) -> np.ndarray:
        return self._poses.copy()

    def body_velocities(self) -> np.ndarray:
        return self._velocities.copy()

    def joint_states(self) -> tuple[np.ndarray, np.ndarray]:
        return self._angles.copy(), self._rates.copy()

    # -- magnets --------------------------------------------------------------------------------

    def _magnet_positions(self, poses: np.ndarray) -> np.ndarray:
        """Magnet centres in the plane, metres: (..., n_magnets, 2) from poses (..., n_bodies, 3)."""
        rows = poses[..., self._site_rows, :]
        heading = np.stack([np.cos(rows[..., 2]), np.sin(rows[..., 2])], axis=-1)
        return rows[..., :2] + self._site_offsets[:, None] * heading

    def _pair_gaps(self, positions: np.ndarray) -> np.ndarray:
        """Centre offsets of every magnet pair of different owners, (..., n_pairs, 2), metres."""
        return positions[..., self._pair_i, :] - positions[..., self._pair_j, :]

    def _touching_now(self, gaps: np.ndarray) -> set[Pair]:
        """Pairs whose centres are closer than 2 radii, from their offsets (n_pairs, 2)."""
        reach2 = (2 * self.spec.magnets.radius) ** 2
        return {self._pair_keys[k] for k in np.flatnonzero(np.einsum("pi,pi->p", gaps, gaps) < reach2)}

    def _swept_contacts(self, gaps: np.ndarray) -> set[Pair]:
        """Pairs whose centres came closer than 2 radii, moving linearly between K samples of their
        offsets (K, n_pairs, 2)."""
        d0, e = gaps[:-1], np.diff(gaps, axis=0)
        ee = np.einsum("kpi,kpi->kp", e, e)
        de = np.einsum("kpi,kpi->kp", d0, e)
        s = np.clip(-de / np.where(ee > 0, ee, 1.0), 0.0, 1.0)
        closest2 = np.einsum("kpi,kpi->kp", d0, d0) + s * (2 * de + s * ee)
        reach2 = (2 * self.spec.magnets.radius) ** 2
        return {self._pair_keys[k] for k in np.flatnonzero(closest2.min(axis=0) < reach2)}

    def magnet_contacts(self) -> set[Pair]:
        return self._touched | self._touching

    def connect(self, a: str, b: str) -> None:
        key = pair(a, b)
        if key in self._welds:
            return
        if a not in self._sites or b not in self._sites:
            raise KeyError(f"unknown magnet in {key}; magnets are {sorted(self._sites)}")
        index = self._body_index
        body_a, body_b = self._sites[key[0]].body, self._sites[key[1]].body
        self._weld(key, relative_pose(self._poses[index[body_a]], self._poses[index[body_b]]))

    def _engine_body(self, name: str) -> tuple[int, int]:
        """(body unique id, link index) of a body by name (link index -1: the base)."""
        for a, arm in enumerate(self.spec.arms):
            for i in range(3):
                if name == f"{arm.name}.link{i}":
                    return self._arm_ids[a], i
        return self._free_ids[[f.name for f in self._free].index(name)], -1

    def _weld(self, key: Pair, rel: tuple[float, float, float]) -> None:
        """A fixed joint holding b's centre at `rel` (x, y, angle) in a's frame, at seated heights."""
        name_a, name_b = self._sites[key[0]].body, self._sites[key[1]].body
        body_a, link_a = self._engine_body(name_a)
        body_b, link_b = self._engine_body(name_b)
        dz = self.body_height(name_b) - self.body_height(name_a)
        uid = self._p.createConstraint(
            body_a,
            link_a,
            body_b,
            link_b,
            p.JOINT_FIXED,
            (0.0, 0.0, 0.0),
            parentFramePosition=(rel[0], rel[1], dz),
            childFramePosition=(0.0, 0.0, 0.0),
            parentFrameOrientation=shapes.yaw_quaternion(rel[2]),
            childFrameOrientation=NO_ROTATION,
        )
        self._p.changeConstraint(uid, maxForce=self.options.weld_max_force)
        self._welds[key] = uid
        self._weld_poses[key] = tuple(float(v) for v in rel)

    def disconnect(self, a: str, b: str) -> None:
        key = pair(a, b)
        uid = self._welds.pop(key, None)
        if uid is not None:
            self._p.removeConstraint(uid)
            del self._weld_poses[key]

    def connections(self) -> tuple[Pair, ...]:
        return tuple(sorted(self._welds))

    # -- camera ---------------------------------------------------------------------------------

    def render_native(self, width: int, height: int) -> np.ndarray:
        """Top-down TinyRenderer image of the arena and its walls, (height, width, 3) uint8.

        The camera looks straight down from far away through a narrow frustum whose footprint on the
        table is exactly the outer wall rectangle (TinyRenderer draws nothing with an orthographic
        matrix); at that distance the arm plane's perspective scale differs by < 0.5 %. Pixels that
        show no body (depth = far plane) get the table's colours: the spec's background and goal band.
        """
        if self._camera is None:
            self._camera = self._camera_matrices()
        view, projection = self._camera
        self._place_markers()
        _, _, rgba, depth, _ = self._p.getCameraImage(
            int(width),
            int(height),
            viewMatrix=view,
            projectionMatrix=projection,
            shadow=0,
            lightAmbientCoeff=1.0,  # flat colours: exactly the spec's
            lightDiffuseCoeff=0.0,
            lightSpecularCoeff=0.0,
            renderer=p.ER_TINY_RENDERER,
            flags=p.ER_NO_SEGMENTATION_MASK,
        )
        rgb = np.reshape(rgba, (height, width, 4))[:, :, :3]
        table = np.reshape(depth, (height, width, 1)) >= 1.0
        return np.where(table, self._floor(int(width), int(height)), rgb).astype(np.uint8)

    def _place_markers(self) -> None:
        """Move a yellow disc over every magnet. Markers are static bodies with a visual only (no
        collision, no mass), so they never touch the physics; they are made at the first frame after a
        build, as single mesh visuals (TinyRenderer tessellates spheres and cylinders slowly, and leaks
        memory on meshes inside visual arrays)."""
        c, positions = self._p, self._magnet_positions(self._poses)
        if not self._markers:
            vertices, indices = shapes.disc_vertices(self.spec.magnets.radius)
            rgba = shapes.rgba(self.spec.render.magnet)
            for _ in self._magnets:
                disc = c.createVisualShape(p.GEOM_MESH, vertices=vertices, indices=indices, rgbaColor=rgba)
                self._markers.append(
                    c.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=disc)
                )
        for site, marker, (x, y) in zip(self._magnets, self._markers, positions, strict=True):
            info = self._bodies_info[self._body_index[site.body]]
            top = (
                self.body_height(site.body) + (info.width if info.kind == "link" else 2 * self._heights[site.body]) / 2
            )
            c.resetBasePositionAndOrientation(marker, (float(x), float(y), top + 0.001), NO_ROTATION)

    def _floor(self, width: int, height: int) -> np.ndarray:
        """The bare table as the camera sees it: background with the goal band, (height, width, 3) uint8."""
        if (width, height) in self._floors:
            return self._floors[width, height]
        arena, colours = self.spec.arena, self.spec.render
        t = arena.wall_thickness
        x = -t + (np.arange(width) + 0.5) * (arena.width + 2 * t) / width
        y = arena.height + t - (np.arange(height) + 0.5) * (arena.height + 2 * t) / height  # row 0 on top
        goal = (
            (y[:, None] < self.spec.goal.y_max)
            & (y[:, None] >= 0.0)
            & (x[None, :] >= 0.0)
            & (x[None, :] <= arena.width)
        )
        floor = np.empty((height, width, 3), dtype=np.uint8)
        floor[:] = colours.background
        floor[goal] = colours.goal
        self._floors[width, height] = floor
        return floor

    def _camera_matrices(self) -> tuple[list[float], list[float]]:
        arena = self.spec.arena
        t = arena.wall_thickness
        cx, cy = arena.width / 2, arena.height / 2
        distance = 20.0 * max(arena.width, arena.height)
        near, far = distance - 1.0, distance + 1.0
        view = p.computeViewMatrix([cx, cy, distance], [cx, cy, 0.0], [0.0, 1.0, 0.0])
        sx, sy = (cx + t) * near / distance, (cy + t) * near / distance  # footprint at z = 0
        projection = p.computeProjectionMatrix(-sx, sx, -sy, sy, near, far)
        return list(view), list(projection)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._p.disconnect()
            self._welds.clear()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # at interpreter shutdown pybullet may be gone already
            self.close()
