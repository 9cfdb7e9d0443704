"""The oracle's GOAL macro-step: park the idle arm, bring a rake of the held tools beside the
target, hook it and pull the target home.

A mixin of `Oracle` (it reads the attributes `Oracle.__init__` sets and calls its motion and
geometry methods)."""

from __future__ import annotations

import math

import numpy as np

from flatland_tools.oracle.kinematics import ArmModel, _heading, _rotate, _unit, _wrap
from flatland_tools.oracle.stages import (
    DOWN,
    MARGIN,
    PULL_STEP,
    Goal,
    GoalFn,
    Rake,
    Snapshot,
    Stage,
    fixed,
)


class DragMixin:
    """Parking, rakes, hooks and pulls for `Oracle` (see the module docstring)."""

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
        first = [Stage(fixed(retreat), max_steps=15)] if retreat else []
        return [*first, Stage(fixed({}), joints=idle, max_steps=25)]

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
        stages = [Stage(fixed({arm: g}), joints=idle) for g in route]
        stages.append(Stage(fixed({arm: Goal(rake.joint, pre, phi, tol=0.01, tol_phi=0.04, speed=0.04)}), joints=idle))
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
