"""The oracle's geometry: which tools each arm carries, and whether a planned motion stays clear
(of free magnets it could weld to by accident, of the target, of the walls), with waypoints if not.

A mixin of `Oracle`: its methods read the attributes `Oracle.__init__` sets (``arms``, ``sites``,
``site_index``, ``compatible``, ``spec``, ``radius``, ``_tool_specs``, ``_tool_magnets``)."""

from __future__ import annotations

import numpy as np

from flatland_tools.oracle.kinematics import ArmModel, _rotate, _unit, _wrap
from flatland_tools.oracle.stages import (
    CLEARANCE,
    MARGIN,
    Goal,
    Snapshot,
)
from flatland_tools.spec import layout


class GeometryMixin:
    """Assemblies, clearance checks and routing for `Oracle` (see the module docstring)."""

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
