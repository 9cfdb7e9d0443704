"""Building the PyBullet scene: seat heights, the arm plane, friction coefficients, and the table,
walls, arms and free bodies (see `backend`'s docstring for the engine choices).

A mixin of `PybulletBackend`: its methods read the attributes `PybulletBackend.__init__` sets
(``spec``, ``options``, ``_p``, ``_dt``, ``_free``, ``_magnets``, ``_heights``, ``_arm_z``, ``_mu``)."""

from __future__ import annotations

import math

import pybullet as p

from flatland_tools.backends.base import Pair
from flatland_tools.backends.pybullet import shapes
from flatland_tools.backends.pybullet.client import LINK, NO_ROTATION, TABLE, TARGET, TOOL, WALL
from flatland_tools.spec import layout
from flatland_tools.spec.scene import ArmSpec


class SceneMixin:
    """Scene geometry and construction for `PybulletBackend` (see the module docstring)."""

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
