"""What the oracle's plans are made of: a `Snapshot` of the world, `Goal` poses, `Stage` s of goals
pursued together, and the `Rake` a held tool offers for dragging (metres, radians)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from flatland_tools.oracle.kinematics import _rotate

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


def fixed(goals: dict[int, Goal]) -> GoalFn:
    """A goal function that always asks for the same goals."""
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
