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

import numpy as np

from flatland_tools.macro_steps import GOAL, PAIR, MacroStep
from flatland_tools.oracle.drag import DragMixin
from flatland_tools.oracle.geometry import GeometryMixin
from flatland_tools.oracle.join import JoinMixin
from flatland_tools.oracle.kinematics import ArmModel, _heading, _rotate, _unit, _wrap, dls_rates
from flatland_tools.oracle.stages import (
    MARGIN,
    PRE_DISTANCE,
    Goal,
    Snapshot,
    Stage,
    fixed,
)
from flatland_tools.spec import layout
from flatland_tools.world import World

# -- the oracle ------------------------------------------------------------------------------------


class Oracle(GeometryMixin, DragMixin, JoinMixin):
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
        self._stages = stages or [Stage(fixed({}))]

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

        return [Stage(fixed({arm: g})) for g in goals] + [Stage(grasp)]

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
