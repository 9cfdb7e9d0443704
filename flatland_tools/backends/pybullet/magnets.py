"""Magnets on PyBullet: contacts from poses (sampled, with a swept closest-approach test in between)
and welds as JOINT_FIXED constraints at the bodies' planar relative pose.

A mixin of `PybulletBackend`: its methods read the attributes `PybulletBackend.__init__` and
`_build` set (``spec``, ``options``, ``_p``, ``_magnets``, ``_sites``, ``_body_index``, ``_poses``, ``_welds``)."""

from __future__ import annotations

import numpy as np
import pybullet as p

from flatland_tools.backends.base import Pair, pair, relative_pose
from flatland_tools.backends.pybullet import shapes
from flatland_tools.backends.pybullet.client import NO_ROTATION


class MagnetsMixin:
    """Magnet contacts and welds for `PybulletBackend` (see the module docstring)."""

    # -- magnets --------------------------------------------------------------------------------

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
