"""The oracle's PAIR macro-step between two tool magnets: choose the mover and the anchor, find a
build pose where both arms meet (or an approach onto a free anchor), and stage the join.

A mixin of `Oracle` (it reads the attributes `Oracle.__init__` sets and calls its motion and
geometry methods)."""

from __future__ import annotations

import math

import numpy as np

from flatland_tools.oracle.kinematics import _heading, _rotate, _unit, _wrap
from flatland_tools.oracle.stages import (
    MARGIN,
    PRE_DISTANCE,
    Goal,
    GoalFn,
    Snapshot,
    Stage,
    fixed,
)


class JoinMixin:
    """Joining two tool magnets for `Oracle` (see the module docstring)."""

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
                stages.append(Stage(fixed({j: g})))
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
