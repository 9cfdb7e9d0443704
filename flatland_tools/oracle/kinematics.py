"""Planar 3-link arm kinematics for the oracle: analytic IK (both elbow branches, limits and walls
checked), Jacobians through a held tool, and damped-least-squares joint rates."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flatland_tools.spec.scene import SceneSpec

# -- small geometry helpers ------------------------------------------------------------------------


def _wrap(angle: np.ndarray | float) -> np.ndarray | float:
    """Angle(s) wrapped to [-pi, pi), radians."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


def _rotate(v: np.ndarray, angle: np.ndarray | float) -> np.ndarray:
    """Vectors (..., 2) rotated counter-clockwise by `angle` (broadcast over the leading axes)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def _heading(v: np.ndarray) -> float:
    return float(math.atan2(v[1], v[0]))


def _unit(angle: float) -> np.ndarray:
    return np.array([math.cos(angle), math.sin(angle)])


# -- kinematics ------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ArmModel:
    """Planar kinematics of one 3-link arm (metres, radians), built from its `ArmSpec`.

    The last link's frame has its origin at the wrist pivot and its x axis along the link;
    points "local" to an arm are in that frame.
    """

    name: str
    index: int
    base: np.ndarray
    lengths: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    max_speed: float
    """Joint speed for a command of 1, rad/s."""
    bounds: tuple[float, float, float, float]
    """(x_min, x_max, y_min, y_max) that the elbow, wrist and hand must stay within, metres."""

    @classmethod
    def from_spec(cls, spec: SceneSpec, index: int) -> ArmModel:
        arm = spec.arms[index]
        pad = arm.link_width / 2 + 0.01
        return cls(
            name=arm.name,
            index=index,
            base=np.asarray(arm.base, dtype=float),
            lengths=np.asarray(arm.link_lengths, dtype=float),
            lower=np.asarray(arm.joint_lower, dtype=float),
            upper=np.asarray(arm.joint_upper, dtype=float),
            max_speed=arm.max_speed,
            bounds=(pad, spec.arena.width - pad, pad, spec.arena.height - pad),
        )

    @property
    def joints(self) -> slice:
        """This arm's entries in the joint vector."""
        return slice(3 * self.index, 3 * self.index + 3)

    @property
    def hand(self) -> np.ndarray:
        """The hand magnet in the last link's frame."""
        return np.array([self.lengths[2], 0.0])

    def points(self, q: np.ndarray) -> np.ndarray:
        """Elbow, wrist and hand positions for joint angles q (..., 3): shape (..., 3, 2)."""
        absolute = np.cumsum(q, axis=-1)
        steps = self.lengths[:, None] * np.stack([np.cos(absolute), np.sin(absolute)], axis=-1)
        return self.base + np.cumsum(steps, axis=-2)

    def frame(self, q: np.ndarray) -> tuple[np.ndarray, float]:
        """The last link's frame for joint angles q (3,): wrist position (2,) and angle (rad)."""
        return self.points(q)[1], float(np.sum(q))

    def solve(self, wrist: np.ndarray, phi: np.ndarray, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles placing the last link's frame at `wrist` (n, 2) with angle `phi` (n,).

        Returns q (n, 2, 3) for the two elbow branches and a mask (n, 2) of the solutions within
        the joint limits (less `margin`, rad) whose elbow, wrist and hand stay inside the walls.
        """
        wrist = np.atleast_2d(wrist)
        phi = np.atleast_1d(phi)
        d = wrist - self.base
        l1, l2 = self.lengths[0], self.lengths[1]
        c2 = (np.sum(d * d, axis=-1) - l1 * l1 - l2 * l2) / (2 * l1 * l2)
        q2 = np.arccos(np.clip(c2, -1.0, 1.0))[:, None] * np.array([1.0, -1.0])
        q1 = _wrap(np.arctan2(d[:, 1], d[:, 0])[:, None] - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2)))
        q3 = _wrap(phi[:, None] - q1 - q2)
        q = np.stack([q1, q2, q3], axis=-1)
        ok = (np.abs(c2) <= 1.0)[:, None] & np.all((q >= self.lower + margin) & (q <= self.upper - margin), axis=-1)
        pts = self.points(q)
        x0, x1, y0, y1 = self.bounds
        inside = (pts[..., 0] >= x0) & (pts[..., 0] <= x1) & (pts[..., 1] >= y0) & (pts[..., 1] <= y1)
        return q, ok & np.all(inside, axis=-1)

    def frame_of(self, q: np.ndarray) -> tuple[float, float, float]:
        """`frame` in plain floats (the per-step fast path): wrist x, y (metres) and angle (rad)."""
        a0 = float(q[0])
        a1 = a0 + float(q[1])
        l0, l1 = float(self.lengths[0]), float(self.lengths[1])
        x = float(self.base[0]) + l0 * math.cos(a0) + l1 * math.cos(a1)
        y = float(self.base[1]) + l0 * math.sin(a0) + l1 * math.sin(a1)
        return x, y, a1 + float(q[2])

    def solve_one(self, x: float, y: float, phi: float) -> list[tuple[float, float, float] | None]:
        """`solve` for one pose in plain floats: the two elbow branches, None where not valid."""
        bx, by = float(self.base[0]), float(self.base[1])
        l0, l1, l2 = (float(v) for v in self.lengths)
        dx, dy = x - bx, y - by
        c2 = (dx * dx + dy * dy - l0 * l0 - l1 * l1) / (2 * l0 * l1)
        if abs(c2) > 1.0:
            return [None, None]
        x0, x1, y0, y1 = self.bounds
        out: list[tuple[float, float, float] | None] = []
        for sign in (1.0, -1.0):
            q2 = sign * math.acos(c2)
            q1 = (math.atan2(dy, dx) - math.atan2(l1 * math.sin(q2), l0 + l1 * math.cos(q2)) + math.pi) % (
                2 * math.pi
            ) - math.pi
            q3 = (phi - q1 - q2 + math.pi) % (2 * math.pi) - math.pi
            q = (q1, q2, q3)
            valid = all(lo <= v <= hi for v, lo, hi in zip(q, self.lower, self.upper, strict=True))
            ex, ey = bx + l0 * math.cos(q1), by + l0 * math.sin(q1)
            hx, hy = x + l2 * math.cos(phi), y + l2 * math.sin(phi)
            valid = valid and all(x0 <= px <= x1 and y0 <= py <= y1 for px, py in ((ex, ey), (x, y), (hx, hy)))
            out.append(q if valid else None)
        return out

    def nearest(self, q: np.ndarray, ok: np.ndarray, q_now: np.ndarray) -> tuple[np.ndarray | None, float]:
        """The valid solution (of `solve`'s output) nearest `q_now`, and its joint distance (rad)."""
        flat_q, flat_ok = q.reshape(-1, 3), ok.reshape(-1)
        if not flat_ok.any():
            return None, math.inf
        cost = np.where(flat_ok, np.abs(flat_q - q_now).sum(axis=1), np.inf)
        best = int(np.argmin(cost))
        return flat_q[best], float(cost[best])

    def reach_cost(self, wrist: np.ndarray, phi: np.ndarray, q_now: np.ndarray, margin: float) -> np.ndarray:
        """Joint distance (n,) from `q_now` to the nearest valid solution of each pose (inf if none)."""
        q, ok = self.solve(wrist, phi, margin)
        return np.where(ok, np.abs(q - q_now).sum(axis=-1), np.inf).min(axis=1)

    def jacobian(self, q: np.ndarray, local: np.ndarray) -> np.ndarray:
        """d(point x, point y, link angle)/dq (3, 3) for a point fixed in the last link's frame."""
        pts = self.points(q)
        wrist, phi = pts[1], float(np.sum(q))
        point = wrist + _rotate(local, phi)
        pivots = np.vstack([self.base, pts[0], pts[1]])
        r = point - pivots
        return np.vstack([-r[:, 1], r[:, 0], np.ones(3)])


def dls_rates(jac: np.ndarray, error: np.ndarray, q: np.ndarray, arm: ArmModel, damping: float = 0.05) -> np.ndarray:
    """Damped least-squares joint step (3,) towards `error` (rows of `jac`), joints at limits dropped."""
    free = np.ones(3, dtype=bool)
    dq = np.zeros(3)
    for _ in range(3):
        j = jac[:, free]
        step = j.T @ np.linalg.solve(j @ j.T + damping**2 * np.eye(jac.shape[0]), error)
        dq = np.zeros(3)
        dq[free] = step
        blocked = ((q <= arm.lower + 1e-3) & (dq < 0)) | ((q >= arm.upper - 1e-3) & (dq > 0))
        if not blocked.any() or not free[~blocked].any():
            break
        free &= ~blocked
    return dq
