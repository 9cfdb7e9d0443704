"""A scripted oracle: inverse-kinematics control of every macro-step, reading only the `World` API.

It proves a scene solvable and gives the upper bound learned agents are compared with.
`Oracle.act(step)` returns the joint commands for the current world state, `run_macro_step` runs
one macro-step to success or a step cap, `t_tool_plan` / `t_tool_subtasks` are the fixed plan that
builds the T and drags the target home in the ``paper_t_tool`` scene, `single_stick_plan` is the
no-construction baseline, and `OracleWorker` plugs the oracle into `ManagerEnv`.

How an arm moves: every motion is a goal pose of the arm's last link — a point fixed to that link
(the hand magnet, or a magnet of a held tool: welded tools are an extension of the link) and the
link's angle. Each control step the point advances along a straight line by a few centimetres
(the "carrot"), solved by analytic 3-link inverse kinematics (both elbow branches; joint limits
and walls checked). If the goal needs the other elbow branch, the arm moves straight in joint
space to the goal's own solution; if the goal is out of reach, damped least squares on joint rates
(joints held at their limits dropped) takes over.

Plans are short lists of stages: pre-grasp and grasp; build pose, pre-join and join; park the idle
arm, bring a rake under the gap beside the target, up, across over it, and pull. Each move is
simulated kinematically before it is used and rerouted through a waypoint if it would bring two
free magnets close enough to weld by accident or sweep a held tool through the target.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from flatland_tools.oracle.kinematics import ArmModel, _heading, _rotate, _unit, _wrap, dls_rates
from flatland_tools.spec import layout
from flatland_tools.world import GOAL, PAIR, MacroStep, World

CLEARANCE = 0.06
"""Closest a free magnet may pass another free magnet it could weld to, metres."""
PRE_DISTANCE = 0.08
"""How far before a magnet an approach starts, metres."""
MARGIN = 0.05
"""Joint-limit margin kept by planned poses, radians."""
PULL_STEP = 0.03
"""How far the target is pushed per control step while dragging, metres."""
DOWN = np.array([0.0, -1.0])


# -- a read of the world ----------------------------------------------------------------------------


@dataclass
class Snapshot:
    """What the oracle reads from the `World` each control step (metres, radians)."""

    q: np.ndarray
    """Joint angles (n_joints,)."""
    wrist: np.ndarray
    """Measured last-link frame origins (n_arms, 2)."""
    phi: np.ndarray
    """Measured last-link angles (n_arms,)."""
    magnets: np.ndarray
    """Magnet centres (n_magnets, 2)."""
    busy: np.ndarray
    """Whether each magnet is welded (n_magnets,)."""
    target: np.ndarray
    """Target pose (3,)."""
    tools: dict[str, np.ndarray]
    """Tool name -> pose (3,)."""
    held: list[frozenset[str]]
    """For each arm, the tools welded to it (directly or through other tools)."""
    holders: dict[str, tuple[int, ...]]
    """Tool name -> the arms holding it."""
    connections: tuple[tuple[str, str], ...]

    def to_local(self, arm: int, points: np.ndarray) -> np.ndarray:
        return _rotate(np.asarray(points) - self.wrist[arm], -self.phi[arm])

    def to_world(self, arm: int, local: np.ndarray) -> np.ndarray:
        return self.wrist[arm] + _rotate(np.asarray(local), self.phi[arm])


@dataclass
class Goal:
    """Bring `local` (a point fixed to the arm's last link) to `point` with the link at angle `phi`."""

    local: np.ndarray
    point: np.ndarray
    phi: float
    tol: float = 0.01
    """Position tolerance, metres."""
    tol_phi: float = 0.05
    """Angle tolerance, radians."""
    speed: float = 0.05
    """Largest carrot advance per control step, metres."""


GoalFn = Callable[[Snapshot], dict[int, Goal] | None]


@dataclass
class Stage:
    """Goals pursued together until all are reached (or `max_steps` pass); arms without one hold still."""

    goals: GoalFn
    """Snapshot -> arm index -> goal; None asks for a new plan."""
    joints: dict[int, np.ndarray] = field(default_factory=dict)
    """Arm index -> joint angles to drive to directly (parking)."""
    max_steps: int = 80
    steps: int = 0


def _fixed(goals: dict[int, Goal]) -> GoalFn:
    return lambda snap: goals


@dataclass(frozen=True, eq=False)
class Rake:
    """How a held assembly covers the target, in the carrying arm's last-link frame (metres)."""

    arm: int
    joint: np.ndarray
    """Where the raking tool is attached (the hand, or the weld to the handle)."""
    axis: np.ndarray
    """Unit vector along the raking tool, from the joint towards its free end."""
    normal: np.ndarray
    """Unit normal from the raking tool towards the target's side."""
    reach: float
    """Length of the tool from the joint to the free end, metres."""
    wall: bool
    """A handle stands at the joint on the target's side (a T): pulls may lean along `axis`."""
    thickness: float
    """Half thickness of the raking tool (magnet discs included), metres."""


# -- the oracle ------------------------------------------------------------------------------------


class Oracle:
    """Scripted controller for every macro-step of `world.macro_steps`.

    `act(step)` is a function of the world state plus a small plan cache, rebuilt whenever the
    macro-step changes, `reset()` is called, or the plan asks for it (e.g. the target slipped out
    of the rake). RELEASE is not a joint motion: `act` returns zeros for it and the caller calls
    `world.release(step.a)` (as `run_macro_step` does).
    """

    def __init__(self, world: World) -> None:
        self.world = world
        spec = world.spec
        self.spec = spec
        self.arms = [ArmModel.from_spec(spec, i) for i in range(len(spec.arms))]
        self.arm_index = {a.name: i for i, a in enumerate(spec.arms)}
        self.sites = layout.magnets(spec)
        self.site_index = layout.magnet_index(spec)
        self.compatible = set(layout.compatible_pairs(spec))
        self.dt = spec.physics.control_dt
        self.radius = spec.magnets.radius
        self._tool_specs = {t.name: t for t in spec.tools}
        self._tool_magnets = {
            t.name: [self.site_index[f"{t.name}.{i}"] for i in range(len(t.magnets))] for t in spec.tools
        }
        self._park = [self._park_angles(a) for a in self.arms]
        self.reset()

    def reset(self) -> None:
        """Forget the current plan (call after `world.reset` or `world.set_state`)."""
        self._step: MacroStep | None = None
        self._stages: list[Stage] = []
        self._stage = 0
        self._parked = False

    # -- public ------------------------------------------------------------------------------------

    def act(self, step: MacroStep) -> np.ndarray:
        """Joint commands in [-1, 1], shape (n_joints,), for one control step of `step`."""
        snap = self.snapshot()
        if step != self._step or not self._stages:
            self._replan(step, snap)
        for _ in range(3):
            cmd = self._run_stages(snap)
            if cmd is not None:
                return cmd
            self._replan(step, snap)
        return np.zeros(3 * len(self.arms))

    def snapshot(self) -> Snapshot:
        """Read the world."""
        w = self.world
        poses = w.body_poses()
        index = w.body_index
        wrist = np.empty((len(self.arms), 2))
        phi = np.empty(len(self.arms))
        for i, arm in enumerate(self.arms):
            x, y, angle = poses[index[f"{arm.name}.link2"]]
            wrist[i] = (x, y) - arm.lengths[2] / 2 * np.array([math.cos(angle), math.sin(angle)])
            phi[i] = angle
        connections = w.connections()
        busy = np.zeros(len(self.sites), dtype=bool)
        for a, b in connections:
            busy[self.site_index[a]] = busy[self.site_index[b]] = True
        held, holders = self._assemblies(connections)
        return Snapshot(
            q=w.proprio()[: 3 * len(self.arms)].astype(float),
            wrist=wrist,
            phi=phi,
            magnets=w.magnet_positions(),
            busy=busy,
            target=np.array(w.target_pose(), dtype=float),
            tools={t: poses[index[t]] for t in self._tool_specs},
            held=held,
            holders=holders,
            connections=connections,
        )

    # -- plan execution ----------------------------------------------------------------------------

    def _run_stages(self, snap: Snapshot) -> np.ndarray | None:
        cmd = np.zeros(3 * len(self.arms))
        while True:
            stage = self._stages[self._stage]
            goals = stage.goals(snap)
            if goals is None:
                return None
            last = self._stage == len(self._stages) - 1
            if last or not (self._stage_done(snap, stage, goals) or stage.steps >= stage.max_steps):
                break
            self._stage += 1
        stage.steps += 1
        for i, goal in goals.items():
            cmd[self.arms[i].joints] = self._track(snap, i, goal)
        for i, q_goal in stage.joints.items():
            cmd[self.arms[i].joints] = self._drive(self.arms[i], snap.q[self.arms[i].joints], q_goal)
        return cmd

    def _stage_done(self, snap: Snapshot, stage: Stage, goals: dict[int, Goal]) -> bool:
        for i, goal in goals.items():
            error = np.linalg.norm(snap.to_world(i, goal.local) - goal.point)
            if error > goal.tol or abs(_wrap(goal.phi - snap.phi[i])) > goal.tol_phi:
                return False
        return all(np.abs(q - snap.q[self.arms[i].joints]).max() < 0.05 for i, q in stage.joints.items())

    def _track(self, snap: Snapshot, i: int, goal: Goal) -> np.ndarray:
        """Commands (3,) moving arm `i` one control step towards `goal`."""
        arm = self.arms[i]
        q = snap.q[arm.joints]
        return self._drive(arm, q, self._next_angles(arm, q, goal))

    def _next_angles(self, arm: ArmModel, q: np.ndarray, goal: Goal) -> np.ndarray:
        """Joint angles to head for this step: a straight carrot step on the goal's elbow branch
        where that branch reaches it, else the goal's own angles (a straight move in joint space),
        else (goal out of reach) a damped least-squares step towards it."""
        wx, wy, phi = arm.frame_of(q)
        lx, ly = float(goal.local[0]), float(goal.local[1])
        gx, gy = float(goal.point[0]), float(goal.point[1])
        px = wx + math.cos(phi) * lx - math.sin(phi) * ly
        py = wy + math.sin(phi) * lx + math.cos(phi) * ly
        dx, dy = gx - px, gy - py
        dist = math.hypot(dx, dy)
        if dist > goal.speed:
            dx, dy = dx * goal.speed / dist, dy * goal.speed / dist
        turn = min(0.15, max(-0.15, float(_wrap(goal.phi - phi))))
        g = goal.phi
        solutions = arm.solve_one(gx - math.cos(g) * lx + math.sin(g) * ly, gy - math.sin(g) * lx - math.cos(g) * ly, g)
        valid = [np.array(sol) for sol in solutions if sol is not None]
        if not valid:
            error = np.array([dx, dy, 0.3 * turn])
            return q + dls_rates(arm.jacobian(q, goal.local), error, q, arm)
        q_goal = min(valid, key=lambda sol: float(np.abs(sol - q).sum()))
        c = phi + turn
        carrot = arm.solve_one(
            px + dx - math.cos(c) * lx + math.sin(c) * ly, py + dy - math.sin(c) * lx - math.cos(c) * ly, c
        )[0 if q_goal[1] >= 0 else 1]
        if carrot is not None and max(abs(a - b) for a, b in zip(carrot, q, strict=True)) < 0.5:
            return np.array(carrot)
        return q_goal

    def _simulate(self, arm: ArmModel, q0: np.ndarray, goal: Goal, max_steps: int = 60) -> np.ndarray:
        """Joint angles (n, 3) that `_track` would pass through from `q0` to `goal` if the joints
        followed their commands exactly (two samples per control step)."""
        out = [q0]
        q = q0
        for _ in range(max_steps):
            q_next = q + self._drive(arm, q, self._next_angles(arm, q, goal)) * arm.max_speed * self.dt
            out += [(q + q_next) / 2, q_next]
            q = q_next
            wx, wy, phi = arm.frame_of(q)
            lx, ly = goal.local
            ex = wx + math.cos(phi) * lx - math.sin(phi) * ly - goal.point[0]
            ey = wy + math.sin(phi) * lx + math.cos(phi) * ly - goal.point[1]
            if math.hypot(ex, ey) < goal.tol and abs(_wrap(goal.phi - phi)) < goal.tol_phi:
                break
        return np.array(out)

    def _motion(self, arm: ArmModel, q0: np.ndarray, goal: Goal) -> tuple[list, np.ndarray | None]:
        """Predicted last-link frames [(wrist, angle)] of the move from `q0` to `goal`, and the
        final angles (None if the move does not get there)."""
        path = self._simulate(arm, q0, goal)
        pts = arm.points(path)
        frames = [(pts[k, 1], float(np.sum(path[k]))) for k in range(len(path))]
        wrist, phi = frames[-1]
        arrived = np.linalg.norm(wrist + _rotate(goal.local, phi) - goal.point) < max(goal.tol, 0.02)
        return frames, path[-1] if arrived else None

    def _drive(self, arm: ArmModel, q: np.ndarray, q_goal: np.ndarray, gain: float = 0.9) -> np.ndarray:
        """Joint-speed commands (3,) towards `q_goal`, scaled together so the path stays straight."""
        cmd = gain * (q_goal - q) / (arm.max_speed * self.dt)
        peak = float(np.abs(cmd).max())
        return cmd / peak if peak > 1.0 else cmd

    # -- planning ------------------------------------------------------------------------------------

    def _replan(self, step: MacroStep, snap: Snapshot) -> None:
        if step != self._step:
            self._parked = False
        self._step = step
        self._stage = 0
        stages: list[Stage] | None = None
        if step.kind == PAIR:
            stages = self._plan_pair(step.a, step.b, snap)
        elif step.kind == GOAL:
            stages = self._plan_goal(snap)
        self._stages = stages or [Stage(_fixed({}))]

    def _plan_pair(self, a: str, b: str, snap: Snapshot) -> list[Stage] | None:
        if "target" in (a, b):
            other = b if a == "target" else a
            return self._plan_touch_target(other, snap)
        site_a, site_b = self.sites[self.site_index[a]], self.sites[self.site_index[b]]
        if site_a.kind == layout.HAND and site_b.kind == layout.HAND:
            return self._plan_hands(site_a.owner, site_b.owner, snap)
        if layout.HAND in (site_a.kind, site_b.kind):
            hand, magnet = (site_a, site_b) if site_a.kind == layout.HAND else (site_b, site_a)
            return self._plan_grasp(self.arm_index[hand.owner], magnet.name, snap)
        return self._plan_join(a, b, snap)

    # -- geometry of what the arms carry ------------------------------------------------------------

    def _assemblies(self, connections: tuple[tuple[str, str], ...]) -> tuple[list[frozenset[str]], dict]:
        parent: dict[str, str] = {}

        def find(x: str) -> str:
            while parent.setdefault(x, x) != x:
                x = parent[x]
            return x

        for a, b in connections:
            parent[find(self.sites[self.site_index[a]].owner)] = find(self.sites[self.site_index[b]].owner)
        groups: dict[str, set[str]] = {}
        for owner in [a.name for a in self.arms] + list(self._tool_specs):
            groups.setdefault(find(owner), set()).add(owner)
        held = [frozenset(t for t in groups[find(a.name)] if t in self._tool_specs) for a in self.arms]
        holders = {t: tuple(i for i, tools in enumerate(held) if t in tools) for t in self._tool_specs}
        return held, holders

    def _carrier(self, magnet: str, snap: Snapshot) -> int | None:
        """The arm that moves `magnet` (its own hand, or the first arm holding its tool)."""
        site = self.sites[self.site_index[magnet]]
        if site.kind == layout.HAND:
            return self.arm_index[site.owner]
        arms = snap.holders[site.owner]
        return arms[0] if arms else None

    def _segments(self, tools: frozenset[str], snap: Snapshot) -> list[tuple[np.ndarray, np.ndarray]]:
        out = []
        for name in tools:
            x, y, angle = snap.tools[name]
            half = self._tool_specs[name].length / 2 * _unit(angle)
            out.append((np.array([x, y]) - half, np.array([x, y]) + half))
        return out

    def _body_samples(self, tools: frozenset[str], snap: Snapshot, spacing: float = 0.02) -> np.ndarray:
        """Points along the held tools' axes (n, 2), world frame."""
        pts = [np.zeros((0, 2))]
        for a, b in self._segments(tools, snap):
            n = max(2, int(np.linalg.norm(b - a) / spacing) + 1)
            pts.append(a + np.linspace(0.0, 1.0, n)[:, None] * (b - a))
        return np.vstack(pts)

    def _tool_half_width(self, tools: frozenset[str]) -> float:
        widths = [self._tool_specs[t].width / 2 for t in tools]
        return max([self.radius, *widths])

    def _free_magnets(self, snap: Snapshot, exclude: set[int]) -> np.ndarray:
        return np.array([i for i in range(len(self.sites)) if not snap.busy[i] and i not in exclude], dtype=int)

    def _could_weld(self, i: int, j: int) -> bool:
        a, b = self.sites[i].name, self.sites[j].name
        return (a, b) in self.compatible or (b, a) in self.compatible

    # -- path checks -------------------------------------------------------------------------------

    def _path_clear(self, snap: Snapshot, arm: int, frames: list, allowed: set[int]) -> bool:
        """Whether moving arm `arm` (and what it carries) through `frames` keeps free magnets that
        could weld `CLEARANCE` apart (a pair of magnets both in `allowed` excepted) and keeps its
        tools off the target."""
        if not frames:
            return False
        tools = snap.held[arm]
        moving = [self.site_index[f"{self.arms[arm].name}.hand"]]
        moving += [m for t in tools for m in self._tool_magnets[t]]
        moving = [m for m in moving if not snap.busy[m]]
        static = [m for m in self._free_magnets(snap, set(moving)) if self.sites[m].owner not in tools]
        weld = np.array(
            [[self._could_weld(m, o) and not {m, o} <= allowed for o in static] for m in moving], dtype=bool
        ).reshape(len(moving), len(static))
        wrists = np.array([f[0] for f in frames])
        phis = np.array([f[1] for f in frames])
        if weld.any() and len(frames) > 1:
            local = snap.to_local(arm, snap.magnets[moving])
            track = wrists[:, None, :] + _rotate(local[None, :, :], phis[:, None])
            a, b = track[:-1, :, None, :], track[1:, :, None, :]
            p = snap.magnets[static][None, None, :, :]
            ab = b - a
            t = np.clip(np.sum((p - a) * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-12), 0.0, 1.0)
            close = np.linalg.norm(p - (a + t[..., None] * ab), axis=-1) < CLEARANCE
            # a pair touching now without a weld was just released: the world blocks it until it
            # separates, so only coming back counts
            gap = np.linalg.norm(snap.magnets[moving][:, None, :] - snap.magnets[static][None, :, :], axis=-1)
            released = gap < 2 * self.radius
            apart = np.cumsum(~close, axis=0) > 0
            returned = np.concatenate([np.zeros_like(apart[:1]), apart[:-1]]) & close
            if np.any(weld & np.where(released, returned, close)):
                return False
        if tools:
            body = snap.to_local(arm, self._body_samples(tools, snap))
            placed = wrists[:, None, :] + _rotate(body[None, :, :], phis[:, None])
            if self._hits_target(placed.reshape(-1, 2), snap.target, self._tool_half_width(tools) + 0.03):
                return False
        return True

    def _overlaps_target(self, points: np.ndarray, target: np.ndarray, pad: float) -> np.ndarray:
        """Mask over leading axes: some point (..., n, 2) lies within the target box grown by `pad`."""
        rel = _rotate(points - target[:2], -target[2])
        half = self.spec.target.size / 2 + pad
        return np.any((np.abs(rel[..., 0]) < half) & (np.abs(rel[..., 1]) < half), axis=-1)

    def _hits_target(self, points: np.ndarray, target: np.ndarray, pad: float) -> bool:
        return bool(self._overlaps_target(points, target, pad))

    def _in_arena(self, points: np.ndarray, pad: float) -> np.ndarray:
        """Mask over leading axes: every point (..., n, 2) at least `pad` inside the walls."""
        w, h = self.spec.arena.width, self.spec.arena.height
        x, y = points[..., 0], points[..., 1]
        return np.all((x >= pad) & (x <= w - pad) & (y >= pad) & (y <= h - pad), axis=-1)

    def _route(
        self,
        snap: Snapshot,
        arm: int,
        local: np.ndarray,
        goal: tuple,
        allowed: set[int],
        lead_in: np.ndarray | None = None,
        **kwargs,
    ) -> tuple[list[Goal], bool]:
        """Goals moving `local` from where it is to `goal` = (point, angle), via a waypoint if the
        direct move is not clear (`lead_in`, a unit vector: first try arriving along it), and
        whether the route found is clear; the last goal is `goal`."""
        model = self.arms[arm]
        q0 = snap.q[model.joints]
        final = Goal(local, goal[0], goal[1], **kwargs)
        frames, _ = self._motion(model, q0, final)
        if self._path_clear(snap, arm, frames, allowed):
            return [final], True
        start = snap.to_world(arm, local)
        vias = self._via_candidates(start, goal[0], model)
        if lead_in is not None:
            vias = [goal[0] - d * lead_in for d in (0.15, 0.25)] + vias
        turn = float(_wrap(goal[1] - snap.phi[arm]))
        for via in vias:
            if not self._in_arena(via[None, :], 0.08):
                continue
            for angle in (goal[1], snap.phi[arm] + turn / 2):
                mid = Goal(local, via, float(angle), tol=0.03, tol_phi=0.3)
                _, ok = model.solve(via - _rotate(local, mid.phi), np.array([mid.phi]), MARGIN)
                if not ok.any():
                    continue
                first, q_mid = self._motion(model, q0, mid)
                if q_mid is None or not self._path_clear(snap, arm, first, allowed):
                    continue
                second, _ = self._motion(model, q_mid, final)
                if self._path_clear(snap, arm, second, allowed):
                    return [mid, final], True
        return [final], False

    @staticmethod
    def _via_candidates(start: np.ndarray, end: np.ndarray, arm: ArmModel) -> list[np.ndarray]:
        """Waypoints to try, nearest detours first: beside the straight line, above and below
        either end, and pulled back towards the base."""
        mid = (start + end) / 2
        along = end - start
        norm = float(np.linalg.norm(along))
        perp = np.array([-along[1], along[0]]) / norm if norm > 1e-9 else np.array([0.0, 1.0])
        out = [mid + s * d * perp for d in (0.1, 0.2, 0.3) for s in (1, -1)]
        out += [p + np.array([0.0, dy]) for dy in (-0.15, 0.15) for p in (start, end)]
        out += [arm.base + f * (p - arm.base) for f in (0.7, 0.5) for p in (start, end)]
        return out

    # -- PAIR: a hand grasps a magnet -------------------------------------------------------------

    def _approach_angles(self, arm: int, magnet: str, snap: Snapshot) -> list[float]:
        """Last-link angles to grasp `magnet` with, best first: along the tool into an end magnet,
        across the tool (from the base's side) onto a middle one."""
        site = self.sites[self.site_index[magnet]]
        tool = self._tool_specs[site.owner]
        pose = snap.tools[site.owner]
        pos = snap.magnets[self.site_index[magnet]]
        into = np.array(pose[:2]) - pos
        if np.linalg.norm(into) > 0.25 * tool.length:
            best = _heading(into)
        else:
            normal = _unit(pose[2] + math.pi / 2)
            side = 1.0 if normal @ (pos - self.arms[arm].base) < 0 else -1.0
            best = _heading(side * normal)
        offsets = np.radians([0, 10, -10, 20, -20, 30, -30, 45, -45, 60, -60, 75, -75, 90, -90])
        return [float(best + o) for o in offsets]

    def _plan_grasp(self, arm: int, magnet: str, snap: Snapshot) -> list[Stage] | None:
        """Pre-grasp just outside the magnet (routed around other magnets), then straight in."""
        if self.sites[self.site_index[magnet]].owner in snap.held[arm]:
            return None
        model = self.arms[arm]
        m = self.site_index[magnet]
        local = model.hand
        fallback = None
        for phi in self._approach_angles(arm, magnet, snap):
            pre = snap.magnets[m] - PRE_DISTANCE * _unit(phi)
            wrists = np.array([p - _rotate(local, phi) for p in (snap.magnets[m], pre)])
            _, ok = model.solve(wrists, np.array([phi, phi]), MARGIN)
            if not ok.any(axis=1).all():
                continue
            hand = self.site_index[f"{model.name}.hand"]
            goals, clear = self._route(snap, arm, local, (pre, phi), {hand, m}, _unit(phi), tol=0.012, tol_phi=0.1)
            if clear:
                return self._grasp_stages(arm, local, m, phi, goals)
            fallback = fallback or (phi, goals)
        if fallback is None:
            phi = float(snap.phi[arm])
            fallback = (phi, [])
        return self._grasp_stages(arm, local, m, *fallback)

    def _grasp_stages(self, arm: int, local: np.ndarray, m: int, phi: float, goals: list[Goal]) -> list[Stage]:
        def grasp(s: Snapshot) -> dict[int, Goal]:
            return {arm: Goal(local, s.magnets[m].copy(), phi, tol=0.002, speed=0.025)}

        return [Stage(_fixed({arm: g})) for g in goals] + [Stage(grasp)]

    def _plan_hands(self, a: str, b: str, snap: Snapshot) -> list[Stage]:
        i, j = self.arm_index[a], self.arm_index[b]
        meet = (snap.to_world(i, self.arms[i].hand) + snap.to_world(j, self.arms[j].hand)) / 2

        def goals(s: Snapshot) -> dict[int, Goal]:
            return {k: Goal(self.arms[k].hand, meet, float(s.phi[k]), tol=0.005) for k in (i, j)}

        return [Stage(goals)]

    def _plan_touch_target(self, name: str, snap: Snapshot) -> list[Stage] | None:
        arm = self._carrier(name, snap)
        if arm is None:
            return None
        m = self.site_index[name]
        local = snap.to_local(arm, snap.magnets[m])
        reach = self.spec.target.size / 2 + self.radius - 0.01

        def goals(s: Snapshot) -> dict[int, Goal]:
            point = s.to_world(arm, local)
            away = point - s.target[:2]
            stop = s.target[:2] + reach * away / max(float(np.linalg.norm(away)), 1e-9)
            return {arm: Goal(local, stop, float(s.phi[arm]), tol=0.003, speed=0.03)}

        return [Stage(goals)]

    # -- PAIR: join two tool magnets ----------------------------------------------------------------

    def _is_end(self, magnet: str) -> bool:
        site = self.sites[self.site_index[magnet]]
        return abs(site.offset) > 0.25 * self._tool_specs[site.owner].length

    def _plan_join(self, a: str, b: str, snap: Snapshot) -> list[Stage] | None:
        carriers = {a: self._carrier(a, snap), b: self._carrier(b, snap)}
        owner = {n: self.sites[self.site_index[n]].owner for n in (a, b)}
        if carriers[a] is None and carriers[b] is None:
            return None
        if any(owner[a] in tools and owner[b] in tools for tools in snap.held):
            return None
        # the mover brings an end magnet (if it can) to the anchor
        order = sorted((a, b), key=lambda n: (carriers[n] is None, not self._is_end(n)))
        mover, anchor = order
        i, j = carriers[mover], carriers[anchor]
        assert i is not None
        if j is not None:
            build = self._build_pose(i, mover, j, anchor, snap)
            if build is None:
                return None
            anchor_goal, approach = build
        else:
            anchor_goal, approach = None, self._join_direction(i, mover, anchor, snap)
        if approach is None:
            return None
        return self._join_stages(snap, i, mover, j, anchor, anchor_goal, approach)

    def _join_direction(self, i: int, mover: str, anchor: str, snap: Snapshot) -> float | None:
        """Approach heading (rad) for a mover joining a free anchor tool: across an anchor's middle
        magnet from the mover's side, or straight out of an anchor's end."""
        site = self.sites[self.site_index[anchor]]
        pose = snap.tools[site.owner]
        pos = snap.magnets[self.site_index[anchor]]
        if self._is_end(anchor):
            return _heading(pos - pose[:2])
        normal = _unit(pose[2] + math.pi / 2)
        return _heading(normal if normal @ (snap.to_world(i, self.arms[i].hand) - pos) > 0 else -normal)

    def _mover_offsets(self, i: int, mover: str, snap: Snapshot) -> list[float]:
        """Last-link angle minus approach heading (rad) that points the mover's tool away from the
        joint along the approach (end magnets) or across it (middle magnets)."""
        m = self.site_index[mover]
        pose = snap.tools[self.sites[m].owner]
        if self._is_end(mover):
            centre_local = snap.to_local(i, pose[:2])
            return [-_heading(centre_local - snap.to_local(i, snap.magnets[m]))]
        axis = float(_wrap(pose[2] - snap.phi[i]))
        return [math.pi / 2 - axis, -math.pi / 2 - axis]

    def _build_pose(self, i: int, mover: str, j: int, anchor: str, snap: Snapshot):
        """Where both arms meet: the anchor's magnet at a point M with its tool at angle psi, the
        mover coming across it. Searched over a grid for the least joint travel, preferring a
        level anchor and the mover coming from below. Returns (anchor arm's goal, approach heading)."""
        arm_i, arm_j = self.arms[i], self.arms[j]
        a_idx = self.site_index[anchor]
        anchor_local = snap.to_local(j, snap.magnets[a_idx])
        mover_local = snap.to_local(i, snap.magnets[self.site_index[mover]])
        axis_local = _wrap(snap.tools[self.sites[a_idx].owner][2] - snap.phi[j])
        gx, gy = np.meshgrid(np.arange(0.4, self.spec.arena.width - 0.39, 0.05), np.arange(0.3, 0.86, 0.05))
        grid = np.column_stack([gx.ravel(), gy.ravel()])
        psi, side, offset, k = np.meshgrid(
            np.radians(np.arange(-180, 180, 15)),
            np.array([1.0, -1.0]),
            np.array(self._mover_offsets(i, mover, snap)),
            np.arange(len(grid)),
            indexing="ij",
        )
        psi, side, offset, k = psi.ravel(), side.ravel(), offset.ravel(), k.ravel()
        M = grid[k]
        approach = psi + side * math.pi / 2
        way = np.column_stack([np.cos(approach), np.sin(approach)])
        phi_j = psi - axis_local
        phi_i = approach + offset
        cost = arm_j.reach_cost(M - _rotate(anchor_local, phi_j), phi_j, snap.q[arm_j.joints], MARGIN)
        cost += arm_i.reach_cost(M - _rotate(mover_local, phi_i), phi_i, snap.q[arm_i.joints], MARGIN)
        pre = M + PRE_DISTANCE * way
        cost += np.where(
            np.isfinite(arm_i.reach_cost(pre - _rotate(mover_local, phi_i), phi_i, snap.q[arm_i.joints], MARGIN)),
            0.0,
            np.inf,
        )
        cost += 1.0 + way[:, 1] + np.abs(np.sin(psi))
        hand = pre + _rotate(arm_i.hand - mover_local, phi_i)
        cost += np.clip((0.2 - hand[:, 1]) / 0.1, 0.0, 2.0)
        cost += 2.0 * self._crossing(snap, j, anchor_local, phi_j, M, snap.magnets[self.site_index[mover]], pre, a_idx)
        for c in np.argsort(cost)[:50]:
            if not np.isfinite(cost[c]):
                break
            if self._build_clear(snap, i, mover_local, phi_i[c], M[c], j, anchor_local, phi_j[c]):
                goal = Goal(anchor_local, M[c], float(phi_j[c]), tol=0.01, tol_phi=0.05)
                return goal, float(approach[c])
        return None

    def _crossing(self, snap, j, anchor_local, phi_j, M, start, pre, anchor_idx) -> np.ndarray:
        """Per candidate: 1 where a free magnet of the anchor's tools, once at its build pose, lies
        within 0.15 m of the mover magnet's straight way from `start` to `pre` (k, 2), else 0."""
        magnets = [m for t in snap.held[j] for m in self._tool_magnets[t] if not snap.busy[m] and m != anchor_idx]
        if not magnets:
            return np.zeros(len(M))
        local = snap.to_local(j, snap.magnets[magnets]) - anchor_local
        points = M[:, None, :] + _rotate(local[None, :, :], phi_j[:, None])
        ab = (pre - start)[:, None, :]
        t = np.clip(np.sum((points - start) * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-12), 0, 1)
        dist = np.linalg.norm(points - (start + t[..., None] * ab), axis=-1)
        return (dist.min(axis=1) < 0.15).astype(float)

    def _build_clear(self, snap, i, mover_local, phi_i, M, j, anchor_local, phi_j) -> bool:
        """Whether the built pair stays off the target."""
        for arm, local, phi in ((i, mover_local, phi_i), (j, anchor_local, phi_j)):
            samples = snap.to_local(arm, self._body_samples(snap.held[arm], snap))
            if self._hits_target(M - _rotate(local, phi) + _rotate(samples, phi), snap.target, 0.05):
                return False
        return True

    def _join_stages(self, snap, i, mover, j, anchor, anchor_goal, approach) -> list[Stage]:
        m_idx, a_idx = self.site_index[mover], self.site_index[anchor]
        mover_local = snap.to_local(i, snap.magnets[m_idx])
        phis = [approach + o for o in self._mover_offsets(i, mover, snap)]
        stages: list[Stage] = []
        allowed = {m_idx, a_idx}
        if anchor_goal is not None:
            for g in self._route(snap, j, anchor_goal.local, (anchor_goal.point, anchor_goal.phi), allowed)[0]:
                stages.append(Stage(_fixed({j: g})))
            target_point = anchor_goal.point
        else:
            target_point = snap.magnets[a_idx]
        pre = target_point + PRE_DISTANCE * _unit(approach)
        arm_i = self.arms[i]
        phi_i = phis[0]
        for phi in phis:
            _, ok = arm_i.solve(pre - _rotate(mover_local, phi), np.array([phi]), MARGIN)
            if ok.any():
                phi_i = phi
                break
        # the mover's route is checked from the anchor's destination, so it looks after the anchor moves
        stages.append(Stage(self._lazy_route(i, mover_local, pre, phi_i, allowed, -_unit(approach))))

        def join(s: Snapshot) -> dict[int, Goal]:
            return {i: Goal(mover_local, s.magnets[a_idx].copy(), phi_i, tol=0.002, speed=0.02)}

        stages.append(Stage(join))
        return stages

    def _lazy_route(
        self, arm: int, local: np.ndarray, point: np.ndarray, phi: float, allowed: set[int], lead_in: np.ndarray
    ) -> GoalFn:
        """A goal function that plans its route (with a waypoint if needed) when it first runs."""
        plan: list[Goal] = []

        def goals(s: Snapshot) -> dict[int, Goal]:
            if not plan:
                plan.extend(self._route(s, arm, local, (point, phi), allowed, lead_in, tol=0.01, tol_phi=0.05)[0])
            g = plan[0]
            if len(plan) > 1 and np.linalg.norm(s.to_world(arm, g.local) - g.point) < g.tol:
                plan.pop(0)
            return {arm: plan[0]}

        return goals

    # -- GOAL: rake the target home -----------------------------------------------------------------

    def _park_angles(self, arm: ArmModel) -> np.ndarray:
        """A folded pose on the arm's outer side, out of the way of a drag."""
        outward = 1.0 if arm.base[0] >= self.spec.arena.width / 2 else -1.0
        if outward > 0:
            q = np.array([arm.lower[0] + 0.05, math.radians(150), math.radians(-150)])
        else:
            q = np.array([arm.upper[0] - 0.05, math.radians(-150), math.radians(150)])
        return np.clip(q, arm.lower + 0.02, arm.upper - 0.02)

    def _park_stages(self, snap: Snapshot, idle: dict[int, np.ndarray]) -> list[Stage]:
        """Fold the idle arms away; an arm whose straight fold would sweep its hand over a magnet
        first backs its hand off along its last link."""
        retreat: dict[int, Goal] = {}
        for k, q_park in idle.items():
            model = self.arms[k]
            q0 = snap.q[model.joints]
            if self._path_clear(snap, k, self._joint_frames(model, q0, q_park), set()):
                continue
            hand = snap.to_world(k, model.hand)
            for back in (0.1, 0.2):
                goal = Goal(model.hand, hand - back * _unit(snap.phi[k]), float(snap.phi[k]), tol=0.02)
                frames, q_back = self._motion(model, q0, goal)
                if q_back is not None and self._path_clear(
                    snap, k, frames + self._joint_frames(model, q_back, q_park), set()
                ):
                    retreat[k] = goal
                    break
        first = [Stage(_fixed(retreat), max_steps=15)] if retreat else []
        return [*first, Stage(_fixed({}), joints=idle, max_steps=25)]

    def _joint_frames(self, arm: ArmModel, q0: np.ndarray, q1: np.ndarray, n: int = 16) -> list:
        """Last-link frames along a straight joint-space move from `q0` to `q1`."""
        path = q0 + np.linspace(0.0, 1.0, n)[:, None] * (q1 - q0)
        pts = arm.points(path)
        return [(pts[k, 1], float(np.sum(path[k]))) for k in range(n)]

    def _rakes(self, arm: int, snap: Snapshot) -> list[Rake]:
        """Ways the tools held by `arm` can cover the target: each tool, from where it is attached
        (hand or weld), towards either end that leaves room for the target, on either side."""
        tools = snap.held[arm]
        hand = self.site_index[f"{self.arms[arm].name}.hand"]
        attached: dict[str, list[tuple[int, int]]] = {}
        for a, b in snap.connections:
            ia, ib = self.site_index[a], self.site_index[b]
            for x, y in ((ia, ib), (ib, ia)):
                if self.sites[x].owner in tools:
                    attached.setdefault(self.sites[x].owner, []).append((x, y))
        size = self.spec.target.size
        thickness = self._tool_half_width(tools)
        out: list[Rake] = []
        for name in tools:
            x, y, angle = snap.tools[name]
            centre = np.array([x, y])
            half = self._tool_specs[name].length / 2
            for own, partner in attached.get(name, []):
                joint_world = snap.magnets[own]
                if partner != hand and self.sites[partner].owner not in tools:
                    continue
                s_joint = float((joint_world - centre) @ _unit(angle))
                others = [t for t in tools if t != name]
                handle = self.sites[partner].owner if self.sites[partner].owner in others else None
                for direction in (1.0, -1.0):
                    free = half - direction * s_joint
                    if free < size + 0.03:
                        continue
                    u = direction * _unit(angle)
                    for side in (1.0, -1.0):
                        n = side * np.array([-u[1], u[0]])
                        wall = False
                        if handle is not None:
                            hx, hy, _ = snap.tools[handle]
                            wall = float((np.array([hx, hy]) - joint_world) @ n) > 0.05
                        out.append(
                            Rake(
                                arm=arm,
                                joint=snap.to_local(arm, joint_world),
                                axis=_rotate(u, -snap.phi[arm]),
                                normal=_rotate(n, -snap.phi[arm]),
                                reach=free,
                                wall=wall,
                                thickness=thickness,
                            )
                        )
        return out

    def _support(self, heading: np.ndarray | float, target_angle: float) -> np.ndarray:
        """Half-extent of the target box along a direction at `heading` (rad), metres."""
        beta = np.asarray(heading) - target_angle
        return self.spec.target.size / 2 * (np.abs(np.cos(beta)) + np.abs(np.sin(beta)))

    def _plan_goal(self, snap: Snapshot) -> list[Stage] | None:
        """Park the idle arms; bring a rake of the held tools below the gap beside the target,
        up into it, across over the target, then pull (`_pull`). Hooks are tried best first
        until one has a clear route."""
        hooks = [
            h for i in range(len(self.arms)) if snap.held[i] for r in self._rakes(i, snap) for h in self._hook(r, snap)
        ]
        if not hooks:
            return None
        hooks.sort(key=lambda h: -h[0])
        idle = {k: self._park[k] for k in range(len(self.arms)) if not snap.held[k]}
        if idle and not self._parked:
            self._parked = True  # park first, then plan around the parked arms
            return [*self._park_stages(snap, idle), Stage(lambda s: None)]
        chosen = None
        for _, rake, along, psi in hooks[:8]:
            _, pre, low, phi = self._hook_at(rake, along, psi, snap.target)
            route, clear = self._route(snap, rake.arm, rake.joint, (low, phi), set(), tol=0.02, tol_phi=0.08)
            chosen = chosen or (rake, along, psi, pre, phi, route)
            if clear:
                chosen = (rake, along, psi, pre, phi, route)
                break
        rake, along, psi, pre, phi, route = chosen
        arm = rake.arm
        stages = [Stage(_fixed({arm: g}), joints=idle) for g in route]
        stages.append(Stage(_fixed({arm: Goal(rake.joint, pre, phi, tol=0.01, tol_phi=0.04, speed=0.04)}), joints=idle))
        stages.append(Stage(self._slide(rake, along, psi), joints=idle, max_steps=40))
        stages.append(Stage(self._pull(rake), joints=idle, max_steps=400))
        return stages

    def _hook_poses(self, rake: Rake, along: np.ndarray, psi: np.ndarray, target: np.ndarray):
        """For rake angles `psi` (k,) with the target's centre `along` (k,) the rake: the rake joint
        at the hook (target under the rake), before sliding in, and below that (each (k, 2)), and
        the last link's angles (k,)."""
        u = np.column_stack([np.cos(psi), np.sin(psi)])
        phi = psi - _heading(rake.axis)
        n = _rotate(rake.normal, phi)
        h = self._support(np.arctan2(n[:, 1], n[:, 0]), target[2]) + rake.thickness + 0.006
        hook = target[:2] - along[:, None] * u - h[:, None] * n
        back = rake.reach + self.radius - along + self._support(psi, target[2]) + 0.03
        pre = hook - back[:, None] * u
        return hook, pre, pre + 0.15 * n, phi

    def _hook_at(self, rake: Rake, along: float, psi: float, target: np.ndarray):
        """`_hook_poses` for one rake angle: hook, pre-hook and low joints (2,) and the link angle."""
        hook, pre, low, phi = self._hook_poses(rake, np.array([along]), np.array([psi]), target)
        return hook[0], pre[0], low[0], float(phi[0])

    def _hook(self, rake: Rake, snap: Snapshot) -> list[tuple]:
        """The best few (score, rake, along, psi) for hooking the target with `rake`."""
        a_min, a_max = self._along_range(rake)
        if a_max < a_min:
            return []
        along, psi = np.meshgrid(np.linspace(a_min, a_max, 4), np.radians(np.arange(-180.0, 180.0, 5.0)))
        along, psi = along.ravel(), psi.ravel()
        poses = self._hook_poses(rake, along, psi, snap.target)
        phi = poses[3]
        body = snap.to_local(rake.arm, self._body_samples(snap.held[rake.arm], snap))
        ok = np.ones(len(psi), dtype=bool)
        model = self.arms[rake.arm]
        for joint in poses[:3]:
            wrist = joint - _rotate(rake.joint, phi)
            ok &= np.isfinite(model.reach_cost(wrist, phi, snap.q[model.joints], MARGIN))
            placed = wrist[:, None, :] + _rotate(body[None, :, :], phi[:, None])
            ok &= self._in_arena(placed, rake.thickness + 0.005) & ~self._overlaps_target(placed, snap.target, 0.003)
        if not ok.any():
            return []
        normals = _rotate(rake.normal, phi)
        units = np.column_stack([np.cos(psi), np.sin(psi)])
        quality = self._pull_quality(rake, normals, units)
        score = np.where(ok, quality + 0.1 * along / a_max, -np.inf)
        best = [int(k) for k in np.argsort(-score)[:4] if np.isfinite(score[k])]
        return [(float(score[k]), rake, float(along[k]), float(psi[k])) for k in best]

    def _along_range(self, rake: Rake) -> tuple[float, float]:
        """Where along the rake the target's centre may sit: clear of the joint, under the rake, metres."""
        half = self.spec.target.size / 2
        return self.radius + half * math.sqrt(2) + 0.01, rake.reach - half

    @staticmethod
    def _pull_quality(rake: Rake, n: np.ndarray, u: np.ndarray) -> np.ndarray:
        """How well pulling straight down works from rake poses with normals `n` and axes `u`
        (k, 2): the downward part of the rake's push (for a T, of its cage's bisector); 1 is ideal."""
        if rake.wall:
            bisector = n + u
            return (bisector @ DOWN) / np.linalg.norm(bisector, axis=-1)
        return n @ DOWN

    def _slide(self, rake: Rake, along: float, psi: float) -> GoalFn:
        def goals(s: Snapshot) -> dict[int, Goal]:
            hook, _, _, phi = self._hook_at(rake, along, psi, s.target)
            return {rake.arm: Goal(rake.joint, hook, phi, tol=0.008, tol_phi=0.04, speed=0.03)}

        return goals

    def _cage(self, rake: Rake, centre: np.ndarray, target_angle: float, psis: np.ndarray, along: float, body):
        """Rake joints (k, 2) and link angles (k,) that put the target's centre at `centre` under the
        rake at angles `psis` (k,), and which of them the arm reaches with its tools inside the walls."""
        phis = psis - _heading(rake.axis)
        us = np.stack([np.cos(psis), np.sin(psis)], axis=1)
        ns = _rotate(rake.normal, phis)
        h = self._support(np.arctan2(ns[:, 1], ns[:, 0]), target_angle) + rake.thickness + 0.004
        joints = centre - along * us - h[:, None] * ns
        wrists = joints - _rotate(rake.joint, phis)
        _, ok = self.arms[rake.arm].solve(wrists, phis, 0.02)
        placed = wrists[:, None, :] + _rotate(body[None, :, :], phis[:, None])
        ok = ok.any(axis=1) & self._in_arena(placed, rake.thickness + 0.003)
        quality = self._pull_quality(rake, ns, us)
        return joints, phis, ok, quality

    def _pull(self, rake: Rake) -> GoalFn:
        """Each step: push the target one `PULL_STEP` down (within the rake's cone), turning the
        rake towards its best pulling angle among those the arm can also hold further down;
        None once the target slips out."""
        body_cache: list[np.ndarray] = []
        turns = np.linspace(-0.25, 0.25, 11)
        goal_y = self.spec.goal.y_max - 0.03

        def goals(s: Snapshot) -> dict[int, Goal] | None:
            joint = s.to_world(rake.arm, rake.joint)
            u = _rotate(rake.axis, s.phi[rake.arm])
            n = _rotate(rake.normal, s.phi[rake.arm])
            rel = s.target[:2] - joint
            h_now = float(self._support(_heading(n), s.target[2])) + rake.thickness
            if not (0.0 < rel @ u < rake.reach + 0.01 and 0.0 < rel @ n < h_now + 0.08):
                return None
            if not body_cache:
                body_cache.append(s.to_local(rake.arm, self._body_samples(s.held[rake.arm], s)))
            psis = _heading(u) + turns
            d = self._pull_direction(rake, n, u)
            along_now = float(min(rel @ u, self._along_range(rake)[1]))
            centre = s.target[:2] + PULL_STEP * d
            joints, phis, ok, quality = self._cage(rake, centre, s.target[2], psis, along_now, body_cache[0])
            ahead = s.target[:2] + d * max(0.0, min(0.15, (s.target[1] - goal_y) / max(-d[1], 0.2)))
            _, _, ok_ahead, _ = self._cage(rake, ahead, s.target[2], psis, along_now, body_cache[0])
            if not ok.any():
                return {rake.arm: Goal(rake.joint, joint + PULL_STEP * d, float(s.phi[rake.arm]), speed=0.04)}
            score = np.where(ok, quality - 0.2 * np.abs(turns) + 1.0 * ok_ahead, -np.inf)
            k = int(np.argmax(score))
            return {rake.arm: Goal(rake.joint, joints[k], float(phis[k]), speed=0.06)}

        return goals

    @staticmethod
    def _pull_direction(rake: Rake, n: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Straight down if the rake (and its handle) can push that way, else the nearest direction that works."""
        if rake.wall:  # is down = a n + b u with a, b >= 0?
            det = n[0] * u[1] - n[1] * u[0]
            if abs(det) > 1e-9:
                a = (DOWN[0] * u[1] - DOWN[1] * u[0]) / det
                b = (n[0] * DOWN[1] - n[1] * DOWN[0]) / det
                if a >= 0 and b >= 0:
                    return DOWN
            return n if n @ DOWN >= u @ DOWN else u
        limit = 0.35
        angle = _wrap(_heading(DOWN) - _heading(n))
        return _unit(_heading(n) + float(np.clip(angle, -limit, limit)))
