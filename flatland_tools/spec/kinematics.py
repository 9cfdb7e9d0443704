"""Planar forward kinematics of a 3-link arm (pure numpy; no engine).

Angles follow `flatland_tools.spec.scene`: the shoulder angle is absolute, the
elbow and wrist angles are relative to the previous link.
"""

from __future__ import annotations

import numpy as np

from flatland_tools.spec.scene import ArmSpec


def link_poses(arm: ArmSpec, angles: np.ndarray) -> np.ndarray:
    """Poses of the three link centres, shape (3, 3) as rows (x, y, angle) in metres/radians."""
    q = np.asarray(angles, dtype=float)
    absolute = np.cumsum(q)
    lengths = np.asarray(arm.link_lengths, dtype=float)
    ends = np.cumsum(lengths[:, None] * np.stack([np.cos(absolute), np.sin(absolute)], axis=1), axis=0)
    starts = np.vstack([np.zeros(2), ends[:-1]])
    centres = np.asarray(arm.base, dtype=float) + (starts + ends) / 2
    return np.column_stack([centres, absolute])


def hand_position(arm: ArmSpec, angles: np.ndarray) -> np.ndarray:
    """Position of the hand magnet (tip of the last link), shape (2,), metres."""
    q = np.asarray(angles, dtype=float)
    absolute = np.cumsum(q)
    lengths = np.asarray(arm.link_lengths, dtype=float)
    return np.asarray(arm.base, dtype=float) + np.array(
        [np.sum(lengths * np.cos(absolute)), np.sum(lengths * np.sin(absolute))]
    )
