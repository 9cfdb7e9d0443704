"""The backend contract: what every physics engine offers the engine-agnostic `World`.

Body and magnet names and their order come from `flatland_tools.spec.layout`.
Pose arrays have one row per body in that order: ``(x, y, angle)`` in metres and radians,
in the top-down frame of the spec (3D engines report their planar pose).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from flatland_tools.spec import layout
from flatland_tools.spec.kinematics import link_poses
from flatland_tools.spec.sampling import Layout, nominal_layout
from flatland_tools.spec.scene import SceneSpec

Pair = tuple[str, str]


def pair(a: str, b: str) -> Pair:
    """The canonical (sorted) form of an unordered magnet pair."""
    return (a, b) if a <= b else (b, a)


@dataclass
class BackendState:
    """A complete, engine-neutral snapshot; plain data, picklable.

    Shapes: ``poses`` and ``velocities`` (n_bodies, 3) as (x, y, angle) and (vx, vy, omega);
    ``joint_angles``, ``joint_velocities`` and ``commands`` (n_arms * 3,).
    """

    time: float
    poses: np.ndarray
    velocities: np.ndarray
    joint_angles: np.ndarray
    joint_velocities: np.ndarray
    commands: np.ndarray
    connections: tuple[Pair, ...] = ()
    """Welded magnet pairs, each sorted, in a fixed order."""
    weld_poses: dict[Pair, tuple[float, float, float]] = field(default_factory=dict)
    """For each weld: pose of the second magnet's body in the first's local frame (x, y, angle)."""

    def copy(self) -> BackendState:
        return BackendState(
            time=self.time,
            poses=self.poses.copy(),
            velocities=self.velocities.copy(),
            joint_angles=self.joint_angles.copy(),
            joint_velocities=self.joint_velocities.copy(),
            commands=self.commands.copy(),
            connections=tuple(self.connections),
            weld_poses=dict(self.weld_poses),
        )

    def equals(self, other: BackendState) -> bool:
        """Bit-for-bit equality of every field."""
        return (
            self.time == other.time
            and self.connections == other.connections
            and self.weld_poses == other.weld_poses
            and all(
                np.array_equal(getattr(self, k), getattr(other, k))
                for k in ("poses", "velocities", "joint_angles", "joint_velocities", "commands")
            )
        )


@runtime_checkable
class Backend(Protocol):
    """A physics engine compiled from a `SceneSpec`.

    Rules every implementation keeps:

    * ``step()`` advances exactly ``spec.physics.control_dt`` seconds in fixed substeps.
    * ``get_state()`` re-seats the live world from the state it returns, so that continuing after
      ``get_state()`` and continuing after ``set_state()`` of that state are the same computation.
    * Magnet welds are explicit state: only ``connect``/``disconnect`` (called by the `World`, which
      owns the magnet rule) create or remove them.
    """

    spec: SceneSpec
    name: str

    def get_state(self) -> BackendState: ...

    def set_state(self, state: BackendState) -> None: ...

    def apply_action(self, commands: np.ndarray) -> None:
        """Set joint commands in [-1, 1], shape (n_arms * 3,); held until the next call."""

    def step(self) -> None:
        """Advance one control step."""

    def body_poses(self) -> np.ndarray:
        """Current poses, shape (n_bodies, 3)."""

    def body_velocities(self) -> np.ndarray:
        """Current velocities, shape (n_bodies, 3)."""

    def joint_states(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles and velocities, each shape (n_arms * 3,), radians and rad/s."""

    def magnet_contacts(self) -> set[Pair]:
        """Sorted magnet pairs whose discs touched during the last step (or touch now)."""

    def connect(self, a: str, b: str) -> None:
        """Weld the bodies carrying magnets `a` and `b` at their current relative pose."""

    def disconnect(self, a: str, b: str) -> None:
        """Remove the weld between magnets `a` and `b`."""

    def connections(self) -> tuple[Pair, ...]:
        """Current welds, sorted pairs."""

    @property
    def time(self) -> float:
        """Simulated seconds since the last reset."""

    def render_native(self, width: int, height: int) -> np.ndarray:
        """The engine's own camera image, shape (height, width, 3) uint8."""

    def close(self) -> None: ...


def relative_pose(pose_a: np.ndarray, pose_b: np.ndarray) -> tuple[float, float, float]:
    """Pose of body b in body a's local frame: (x, y, angle)."""
    dx, dy = pose_b[0] - pose_a[0], pose_b[1] - pose_a[1]
    c, s = np.cos(pose_a[2]), np.sin(pose_a[2])
    return (float(c * dx + s * dy), float(-s * dx + c * dy), float(pose_b[2] - pose_a[2]))


def check_commands(commands: Any, size: int) -> np.ndarray:
    """Validate joint commands: shape (size,), real, finite; returns float64 clipped to [-1, 1]."""
    arr = np.asarray(commands)
    if arr.dtype.kind not in "biuf":
        raise TypeError(f"joint commands must be real numbers, got dtype {arr.dtype}")
    if arr.shape != (size,):
        raise ValueError(f"joint commands must have shape ({size},), got {arr.shape}")
    arr = arr.astype(np.float64)
    if not np.isfinite(arr).all():
        raise ValueError(f"joint commands must be finite (no NaN or inf), got {arr.tolist()}")
    return np.minimum(np.maximum(arr, -1.0), 1.0)


def initial_state(spec: SceneSpec, start: Layout | None) -> BackendState:
    """The engine-neutral state at reset: arms at their initial angles, bodies at rest."""
    start = start or nominal_layout(spec)
    index = layout.body_index(spec)
    poses = np.zeros((len(index), 3))
    for arm in spec.arms:
        for i, row in enumerate(link_poses(arm, np.asarray(arm.initial_angles))):
            poses[index[f"{arm.name}.link{i}"]] = row
    for name, pose in start.poses.items():
        poses[index[name]] = pose
    n_joints = 3 * len(spec.arms)
    angles = np.concatenate([np.asarray(arm.initial_angles, dtype=float) for arm in spec.arms])
    return BackendState(
        time=0.0,
        poses=poses,
        velocities=np.zeros_like(poses),
        joint_angles=angles,
        joint_velocities=np.zeros(n_joints),
        commands=np.zeros(n_joints),
    )


def validate_state(state: BackendState, n_bodies: int, n_joints: int) -> None:
    """Raise ValueError unless `state`'s arrays have the shapes of a scene with these counts."""
    if state.poses.shape != (n_bodies, 3) or state.velocities.shape != (n_bodies, 3):
        raise ValueError(f"state has poses of shape {state.poses.shape}; this scene has {n_bodies} bodies")
    for key in ("joint_angles", "joint_velocities", "commands"):
        if np.shape(getattr(state, key)) != (n_joints,):
            raise ValueError(f"state.{key} must have shape ({n_joints},)")


def reseated_snapshot(
    backend: Backend, commands: np.ndarray, weld_poses: dict[Pair, tuple[float, float, float]]
) -> BackendState:
    """Read `backend` into a `BackendState`, then re-seat it from that state (the rule every
    backend's ``get_state`` follows: continuing now equals continuing after ``set_state``)."""
    angles, velocities = backend.joint_states()
    state = BackendState(
        time=backend.time,
        poses=backend.body_poses().copy(),
        velocities=backend.body_velocities(),
        joint_angles=angles,
        joint_velocities=velocities,
        commands=commands.copy(),
        connections=backend.connections(),
        weld_poses=dict(weld_poses),
    )
    backend.set_state(state)
    return state
