"""The backend contract: what every physics engine offers the engine-agnostic `World`.

Body and magnet names and their order come from `flatland_tools.spec.layout`.
Pose arrays have one row per body in that order: ``(x, y, angle)`` in metres and radians,
in the top-down frame of the spec (3D engines report their planar pose).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache
from typing import Any, Protocol, runtime_checkable

import numpy as np

from flatland_tools.spec import layout
from flatland_tools.spec.errors import short
from flatland_tools.spec.kinematics import link_poses
from flatland_tools.spec.sampling import Layout, nominal_layout
from flatland_tools.spec.scene import SceneSpec

Pair = tuple[str, str]

ESCAPE_MARGIN = 0.15
"""How far beyond the walls' outer faces a free body's centre may be before it has escaped, metres.
A strong arm can press a tool a few centimetres into a wall for a step or two before the contact
pushes it back (about once in 30,000 random control steps); 0.15 m past the outer face it has
left the arena (tunnelled or thrown)."""
LINK_SLACK = 0.1
"""How much farther from its arm's base than full stretch a link centre may be, metres (pymunk's
joints stretch ~3 cm under load at the default control step)."""
MAX_LINEAR_SPEED = 50.0
"""Plausible body speed in a state, m/s (random full-speed commands reach ~3 m/s)."""
MAX_ANGULAR_SPEED = 500.0
"""Plausible body or joint rate in a state, rad/s (random full-speed commands reach ~20 rad/s)."""
JOINT_LIMIT_SLACK = math.pi / 2
"""How far past its limits a joint angle in a state may be, radians (pymunk's limits yield ~0.4 rad)."""
WELD_SLACK = 0.25
"""How much farther apart than touching magnets two welded bodies' centres may be, metres."""


class StateError(ValueError):
    """A state does not fit the scene (shapes, names) or is physically implausible; names the field."""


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
    """Validate joint commands: shape (size,), real (not bool), finite; returns float64 clipped to [-1, 1]."""
    if type(commands) is np.ndarray and commands.shape == (size,) and commands.dtype.kind == "f":
        # the common case (a policy's float array) in three numpy calls; a NaN, an inf or a sum that
        # overflows falls through to the full check, which decides
        arr = commands.astype(np.float64)
        if math.isfinite(arr.sum()):
            return np.minimum(np.maximum(arr, -1.0), 1.0, out=arr)
    arr = np.asarray(commands)
    if arr.dtype.kind not in "iuf":  # booleans are not commands: True would silently mean 1.0
        raise TypeError(f"joint commands must be real numbers (not booleans or strings), got dtype {arr.dtype}")
    if arr.shape != (size,):
        raise ValueError(f"joint commands must have shape ({size},), got {arr.shape}")
    arr = arr.astype(np.float64)
    if not np.isfinite(arr).all():
        raise ValueError(f"joint commands must be finite (no NaN or inf), got {arr.tolist()}")
    return np.minimum(np.maximum(arr, -1.0), 1.0)


def initial_state(spec: SceneSpec, start: Layout | None) -> BackendState:
    """The engine-neutral state at reset: arms at their initial angles, bodies at rest."""
    start = start or nominal_layout(spec)
    if not isinstance(start, Layout) or not isinstance(start.poses, dict):
        raise StateError(f"a start layout must be a Layout of name -> (x, y, angle), got {short(start)}")
    index = layout.body_index(spec)
    poses = np.zeros((len(index), 3))
    for arm in spec.arms:
        for i, row in enumerate(link_poses(arm, np.asarray(arm.initial_angles))):
            poses[index[f"{arm.name}.link{i}"]] = row
    free = {b.name for b in layout.bodies(spec) if b.kind != "link"}
    for name, pose in start.poses.items():
        if name not in free:
            raise StateError(f"layout names {short(name)}, not a tool or the target of this scene ({sorted(free)})")
        try:
            poses[index[name]] = pose
        except (TypeError, ValueError):
            raise StateError(f"layout pose of {name!r} must be 3 numbers (x, y, angle), got {short(pose)}") from None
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


def validate_state(state: BackendState, n_bodies: int, n_joints: int, spec: SceneSpec | None = None) -> None:
    """Raise `StateError` unless `state`'s arrays are real, finite and have the shapes of a scene with
    these counts; with `spec`, run every check of `check_state` too."""
    if not isinstance(state, BackendState):
        raise StateError(f"state must be a BackendState, got {short(state)}")
    for key, shape in (
        ("poses", (n_bodies, 3)),
        ("velocities", (n_bodies, 3)),
        ("joint_angles", (n_joints,)),
        ("joint_velocities", (n_joints,)),
        ("commands", (n_joints,)),
    ):
        _check_array(f"state.{key}", getattr(state, key), shape)
    if spec is not None:
        check_state(state, spec)


def _check_array(path: str, value: Any, shape: tuple[int, ...]) -> None:
    if not isinstance(value, np.ndarray) or value.dtype.kind not in "iuf":
        raise StateError(f"{path} must be a real numpy array of shape {shape}, got {short(value)}")
    if value.shape != shape:
        raise StateError(f"{path} must have shape {shape} for this scene, got {value.shape}")
    if not np.isfinite(value).all():
        raise StateError(f"{path} must be finite (no NaN or inf), got {short(value.tolist())}")


@cache
def pose_bounds(spec: SceneSpec) -> tuple[np.ndarray, np.ndarray]:
    """``(centre, scale)``, each (n_bodies, 3): a pose row ``p`` is sane iff
    ``max(|p - centre| * scale) <= 1`` (NaN and inf fail; the angle column only needs to be finite).

    Free bodies: their centre inside the walls' outer faces plus `ESCAPE_MARGIN`. Links: within
    their arm's base +- full stretch to the link centre + `LINK_SLACK`. Read-only arrays.
    """
    arena = spec.arena
    rim = arena.wall_thickness + ESCAPE_MARGIN
    centre = np.zeros((len(layout.bodies(spec)), 3))
    half = np.ones_like(centre)  # angle column: |angle| * 0 is 0 when finite, NaN otherwise
    centre[:, :2] = arena.width / 2, arena.height / 2
    half[:, :2] = arena.width / 2 + rim, arena.height / 2 + rim
    index = layout.body_index(spec)
    for arm in spec.arms:
        for k in range(3):
            row = index[f"{arm.name}.link{k}"]
            centre[row, :2] = arm.base
            half[row, :2] = sum(arm.link_lengths[:k]) + arm.link_lengths[k] / 2 + LINK_SLACK
    scale = 1.0 / half
    scale[:, 2] = 0.0
    centre.setflags(write=False)
    scale.setflags(write=False)
    return centre, scale


def insane_bodies(spec: SceneSpec, poses: np.ndarray) -> list[str]:
    """Names of the bodies whose pose rows in `poses` are non-finite or outside `pose_bounds`."""
    centre, scale = pose_bounds(spec)
    with np.errstate(invalid="ignore"):
        bad = ~(np.abs(poses - centre) * scale <= 1.0).all(axis=1)
    return [layout.bodies(spec)[i].name for i in np.flatnonzero(bad)]


def where(spec: SceneSpec, body: str) -> str:
    """Why body `body` fails `pose_bounds`, for messages."""
    if layout.bodies(spec)[layout.body_index(spec)[body]].kind == "link":
        return f"is not finite or is more than {LINK_SLACK:g} m beyond its arm's reach from the arm's base"
    a = spec.arena
    return (
        f"is not finite or is outside the arena [0, {a.width:g}] x [0, {a.height:g}] m by more than the walls "
        f"({a.wall_thickness:g} m) + {ESCAPE_MARGIN:g} m"
    )


def check_state(state: BackendState, spec: SceneSpec) -> None:
    """Raise `StateError` naming the first field of `state` that does not fit `spec`: shapes and
    finiteness, poses inside the arena (`pose_bounds`), plausible speeds and joint angles, commands
    in [-1, 1], and welds of existing, compatible magnets with plausible relative poses.

    This is the one check every way into a world runs before anything is applied (``World.set_state``,
    ``World.reset`` with a layout, checkpoint loaders via ``world.validate_world_state``)."""
    n_joints = 3 * len(spec.arms)
    validate_state(state, len(layout.bodies(spec)), n_joints)
    _check_time(state.time)
    _check_poses(state.poses, spec)
    _check_speeds(state, spec)
    if np.abs(state.commands).max(initial=0.0) > 1.0:
        raise StateError(f"state.commands must lie in [-1, 1], got {short(state.commands.tolist())}")
    check_pairs("state.connections", state.connections, spec, one_partner=True)
    _check_welds(state, spec)


def _check_time(time: Any) -> None:
    if isinstance(time, bool) or not isinstance(time, int | float | np.integer | np.floating):
        raise StateError(f"state.time must be a number of seconds, got {short(time)}")
    if not math.isfinite(time) or time < 0:
        raise StateError(f"state.time must be finite and >= 0 s, got {short(time)}")


def _check_poses(poses: np.ndarray, spec: SceneSpec) -> None:
    bad = insane_bodies(spec, poses)
    if bad:
        row = layout.body_index(spec)[bad[0]]
        raise StateError(
            f"state.poses[{row}] ({bad[0]}) at {short(poses[row].round(4).tolist())} {where(spec, bad[0])}"
        )


def _check_speeds(state: BackendState, spec: SceneSpec) -> None:
    v = state.velocities
    speed = float(np.hypot(v[:, 0], v[:, 1]).max(initial=0.0))
    if speed > MAX_LINEAR_SPEED:
        raise StateError(f"state.velocities must be at most {MAX_LINEAR_SPEED:g} m/s, got {speed:.4g} m/s")
    for path, rates in (("state.velocities[:, 2]", v[:, 2]), ("state.joint_velocities", state.joint_velocities)):
        top = float(np.abs(rates).max(initial=0.0))
        if top > MAX_ANGULAR_SPEED:
            raise StateError(f"{path} must be at most {MAX_ANGULAR_SPEED:g} rad/s, got {top:.4g} rad/s")
    lower = np.concatenate([arm.joint_lower for arm in spec.arms]) - JOINT_LIMIT_SLACK
    upper = np.concatenate([arm.joint_upper for arm in spec.arms]) + JOINT_LIMIT_SLACK
    outside = np.flatnonzero((state.joint_angles < lower) | (state.joint_angles > upper))
    if outside.size:
        j = int(outside[0])
        raise StateError(
            f"state.joint_angles[{j}] must be within its joint limits +- {JOINT_LIMIT_SLACK:.3g} rad "
            f"([{lower[j]:.3g}, {upper[j]:.3g}]), got {state.joint_angles[j]:.4g}"
        )


def check_pairs(path: str, pairs: Any, spec: SceneSpec, *, one_partner: bool) -> None:
    """Raise `StateError` unless `pairs` is a collection of sorted pairs of magnet names that may weld
    under `spec`'s magnet rules (with `one_partner`, each magnet in at most one pair)."""
    if not isinstance(pairs, tuple | list | set | frozenset):
        raise StateError(f"{path} must be a tuple of magnet-name pairs, got {short(pairs)}")
    valid = set(layout.compatible_pairs(spec))
    seen: set[str] = set()
    for key in pairs:
        if not (isinstance(key, tuple) and len(key) == 2 and all(isinstance(m, str) for m in key)):
            raise StateError(f"{path} must hold (magnet, magnet) name tuples, got {short(key)}")
        if key not in valid:
            names = [m.name for m in layout.magnets(spec)]
            raise StateError(
                f"{path} has {short(key)}, not a sorted pair of magnets that may weld in this scene "
                f"(magnets are {short(names, 120)})"
            )
        if one_partner and seen & set(key):
            raise StateError(f"{path} welds a magnet twice in {short(key)}; a magnet holds one partner")
        seen.update(key)


def _check_welds(state: BackendState, spec: SceneSpec) -> None:
    welds = state.weld_poses
    if not isinstance(welds, dict) or set(welds) != set(state.connections):
        raise StateError("state.weld_poses must have exactly one entry per pair in state.connections")
    sites, bodies = {m.name: m for m in layout.magnets(spec)}, {b.name: b for b in layout.bodies(spec)}
    for key, rel in welds.items():
        ok = isinstance(rel, tuple | list) and len(rel) == 3
        ok = ok and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in rel)
        if not ok:
            raise StateError(f"state.weld_poses[{key}] must be 3 finite numbers (x, y, angle), got {short(rel)}")
        a, b = bodies[sites[key[0]].body], bodies[sites[key[1]].body]
        limit = (a.length + b.length) / 2 + 2 * spec.magnets.radius + WELD_SLACK
        if math.hypot(rel[0], rel[1]) > limit:
            raise StateError(
                f"state.weld_poses[{key}] puts the bodies {math.hypot(rel[0], rel[1]):.3g} m apart; "
                f"welded magnets keep them within {limit:.3g} m"
            )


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
