"""Physical validation of a whole scene: the cross-field checks that keep both engines stable.

Bounds (the measurements behind them: docs/experiments.md, "Physical bounds of a scene"):

* ``physics.control_dt`` at most 0.1 s;
* joint turn per control step (``max_speed * control_dt``) at most 0.15 rad;
* motor authority, ``max_torque / I`` with ``I = m L^2 / 3`` (a link about its joint, or a tool about
  its end, the lightest things a motor swings), at most 45,000 rad/s^2;
* mass ratio between any two bodies at most 100x.

Geometry: arms, tools and the target start inside the walls (at every jitter extreme); the target
does not start in the goal band; it is within reach of an arm and all tools joined end to end; and,
where ``target.needs_tool`` says so, out of reach of every bare hand.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from flatland_tools.spec.errors import SpecError

if TYPE_CHECKING:  # pragma: no cover
    from flatland_tools.spec.scene import ArmSpec, Jitter, SceneSpec, ToolSpec

MAX_CONTROL_DT = 0.1
"""Longest control step, seconds."""
MAX_JOINT_TURN = 0.15
"""Largest ``max_speed * control_dt``: radians a joint may turn in one control step."""
MAX_ANGULAR_ACCELERATION = 45_000.0
"""Largest ``max_torque / (m L^2 / 3)`` over the links of an arm and every tool, rad/s^2."""
MAX_MASS_RATIO = 100.0
"""Largest ratio between the masses of any two bodies."""
_EPS = 1e-9  # tolerance for bounds that the presets meet exactly (1.5 * 0.1 > 0.15 in floats)


def check_scene(spec: SceneSpec) -> None:
    """Raise `SpecError` naming the first field whose value the physics cannot run stably."""
    _check_timing(spec)
    _check_masses(spec)
    box = (spec.arena.width, spec.arena.height)
    for i, arm in enumerate(spec.arms):
        _check_arm_inside(f"arms[{i}]", arm, box)
    for i, tool in enumerate(spec.tools):
        _check_tool_inside(f"tools[{i}]", tool, box)
    _check_target(spec, box)


# -- stability ---------------------------------------------------------------------------------------


def _check_timing(spec: SceneSpec) -> None:
    dt = spec.physics.control_dt
    for i, arm in enumerate(spec.arms):
        turn = arm.max_speed * dt
        if turn > MAX_JOINT_TURN + _EPS:
            raise SpecError(
                f"arms[{i}].max_speed x physics.control_dt must be at most {MAX_JOINT_TURN} rad per control "
                f"step (faster joints break the solver), got {arm.max_speed:g} rad/s x {dt:g} s = {turn:.3g} rad; "
                f"valid max_speed is (0, {MAX_JOINT_TURN / dt:.4g}]"
            )


def _inertia_about_end(mass: float, length: float) -> float:
    return mass * length * length / 3.0


def _check_masses(spec: SceneSpec) -> None:
    named = [(f"arms[{i}].link_masses[{k}]", m) for i, a in enumerate(spec.arms) for k, m in enumerate(a.link_masses)]
    named += [(f"tools[{i}].mass", t.mass) for i, t in enumerate(spec.tools)] + [("target.mass", spec.target.mass)]
    (light, lo), (heavy, hi) = min(named, key=lambda n: n[1]), max(named, key=lambda n: n[1])
    if hi > MAX_MASS_RATIO * lo:
        raise SpecError(
            f"{heavy} ({hi:g} kg) is more than {MAX_MASS_RATIO:g}x {light} ({lo:g} kg): masses must stay within "
            f"{MAX_MASS_RATIO:g}x of each other for the solver to stay stable"
        )
    swung = [(f"tools[{i}]", t.mass, t.length) for i, t in enumerate(spec.tools)]
    for i, arm in enumerate(spec.arms):
        pairs = enumerate(zip(arm.link_masses, arm.link_lengths, strict=True))
        own = [(f"arms[{i}].link{k}", m, n) for k, (m, n) in pairs]
        for what, mass, length in own + swung:
            accel = arm.max_torque / _inertia_about_end(mass, length)
            if accel > MAX_ANGULAR_ACCELERATION:
                top = MAX_ANGULAR_ACCELERATION * _inertia_about_end(mass, length)
                raise SpecError(
                    f"arms[{i}].max_torque must be at most {top:.4g} N m: {arm.max_torque:g} N m would spin {what} "
                    f"({mass:g} kg, {length:g} m) at {accel:.3g} rad/s^2, over the stable "
                    f"{MAX_ANGULAR_ACCELERATION:g} rad/s^2 (make it heavier or longer, or the torque smaller)"
                )


# -- geometry ----------------------------------------------------------------------------------------


def _box_text(box: tuple[float, float]) -> str:
    return f"[0, {box[0]:g}] x [0, {box[1]:g}] m"


def _outside(x: float, y: float, box: tuple[float, float]) -> bool:
    return not (-_EPS <= x <= box[0] + _EPS and -_EPS <= y <= box[1] + _EPS)


def _check_arm_inside(path: str, arm: ArmSpec, box: tuple[float, float]) -> None:
    """Every joint and the hand inside the walls at `arm.initial_angles` (links 1 and 2 hit walls)."""
    x, y = arm.base
    angle = 0.0
    for k, (q, length) in enumerate(zip(arm.initial_angles, arm.link_lengths, strict=True)):
        angle += q
        x, y = x + length * math.cos(angle), y + length * math.sin(angle)
        if _outside(x, y, box):
            end = "the hand" if k == 2 else f"joint {k + 1}"
            raise SpecError(
                f"{path} must start inside the arena {_box_text(box)}: at initial_angles {end} is at "
                f"({x:.3g}, {y:.3g}); change base, link_lengths or initial_angles (or enlarge the arena)"
            )


def _max_abs_trig(lo: float, hi: float, phase: float) -> float:
    """max |cos(a - phase)| for a in [lo, hi] (phase 0: |cos|, pi/2: |sin|)."""
    if hi - lo >= math.pi:
        return 1.0
    k = math.ceil((lo - phase) / math.pi)
    if phase + k * math.pi <= hi:
        return 1.0
    return max(abs(math.cos(lo - phase)), abs(math.cos(hi - phase)))


def _centre_range(centre: float, jitter: float, size: float) -> tuple[float, float]:
    """The extreme centre coordinates `sample_layout` can draw (it clips centres into the arena)."""
    return max(0.0, min(size, centre - jitter)), max(0.0, min(size, centre + jitter))


def _extent(position: tuple[float, float], jitter: Jitter, half: tuple[float, float], box: tuple[float, float]):
    """(x_min, x_max, y_min, y_max) a body can reach at its jitter extremes, with half-extents `half`."""
    x_lo, x_hi = _centre_range(position[0], jitter.x, box[0])
    y_lo, y_hi = _centre_range(position[1], jitter.y, box[1])
    return x_lo - half[0], x_hi + half[0], y_lo - half[1], y_hi + half[1]


def _check_extent(path: str, what: str, extent: tuple[float, ...], box: tuple[float, float], fix: str) -> None:
    x_min, x_max, y_min, y_max = extent
    for name, value, ok in (
        ("x", x_min, x_min >= -_EPS),
        ("x", x_max, x_max <= box[0] + _EPS),
        ("y", y_min, y_min >= -_EPS),
        ("y", y_max, y_max <= box[1] + _EPS),
    ):
        if not ok:
            raise SpecError(
                f"{path} must start inside the arena {_box_text(box)}: {what} reaches {name}={value:.3g} "
                f"at its jitter extremes; {fix}"
            )


def _check_tool_inside(path: str, tool: ToolSpec, box: tuple[float, float]) -> None:
    """Both ends of the tool's axis inside the walls for every pose `sample_layout` can draw."""
    lo, hi = tool.angle - tool.jitter.angle, tool.angle + tool.jitter.angle
    half = (tool.length / 2 * _max_abs_trig(lo, hi, 0.0), tool.length / 2 * _max_abs_trig(lo, hi, math.pi / 2))
    extent = _extent(tool.position, tool.jitter, half, box)
    fix = "move position, shorten length or reduce jitter"
    _check_extent(path, f"its axis (length {tool.length:g} m)", extent, box, fix)


def _target_half_extent(size: float, spread: float) -> float:
    """Half-extent along x (or y) of a square of side `size` turned by up to +-`spread` radians."""
    if spread >= math.pi / 4:
        return size / math.sqrt(2)
    return size / 2 * (math.cos(spread) + math.sin(spread))


def _check_target(spec: SceneSpec, box: tuple[float, float]) -> None:
    t = spec.target
    half = _target_half_extent(t.size, t.jitter.angle)
    extent = _extent(t.position, t.jitter, (half, half), box)
    _check_extent("target", f"its box (size {t.size:g} m)", extent, box, "move position, shrink size or reduce jitter")
    lowest = _centre_range(t.position[1], t.jitter.y, box[1])[0]
    if lowest < spec.goal.y_max:
        raise SpecError(
            f"target.position[1] must keep the target above goal.y_max={spec.goal.y_max:g} m at its jitter extremes "
            f"(else an episode starts solved), got a lowest centre y of {lowest:.3g} m"
        )
    _check_reach(spec, box)


def _distance_to_rect(point: tuple[float, float], rect: tuple[float, float, float, float]) -> tuple[float, float]:
    """(nearest, farthest) distance from `point` to the rectangle (x_lo, x_hi, y_lo, y_hi)."""
    x_lo, x_hi, y_lo, y_hi = rect
    px, py = point
    dx = max(x_lo - px, 0.0, px - x_hi)
    dy = max(y_lo - py, 0.0, py - y_hi)
    far_x, far_y = max(abs(px - x_lo), abs(px - x_hi)), max(abs(py - y_lo), abs(py - y_hi))
    return math.hypot(dx, dy), math.hypot(far_x, far_y)


def _check_reach(spec: SceneSpec, box: tuple[float, float]) -> None:
    """The target's centre region within reach of an arm with every tool, and (if `needs_tool`) of no bare hand."""
    t = spec.target
    x_lo, x_hi = _centre_range(t.position[0], t.jitter.x, box[0])
    y_lo, y_hi = _centre_range(t.position[1], t.jitter.y, box[1])
    rect = (x_lo, x_hi, y_lo, y_hi)
    touch = spec.magnets.radius + t.size / 2  # a hand or a magnet "touches" the target this close
    tools = sum(tool.length for tool in spec.tools)
    corners = [(x, y) for x in (x_lo, x_hi) for y in (y_lo, y_hi)]
    for corner in corners:
        gap = min(math.dist(arm.base, corner) - arm.reach for arm in spec.arms)
        if gap > tools + touch + _EPS:
            raise SpecError(
                f"target.position is out of reach: a layout at ({corner[0]:.3g}, {corner[1]:.3g}) is {gap:.3g} m "
                f"beyond every arm's reach, more than all tools end to end ({tools:g} m) plus {touch:g} m"
            )
    if not t.needs_tool:
        return
    for i, arm in enumerate(spec.arms):
        nearest = _distance_to_rect(arm.base, rect)[0]
        if nearest <= arm.reach + touch:
            raise SpecError(
                f"target.position must be out of reach of every bare hand (target.needs_tool is true): "
                f"arms[{i}] reaches {arm.reach + touch:.3g} m (reach {arm.reach:g} + {touch:g}) but a layout "
                f"puts the target {nearest:.3g} m from its base"
            )
