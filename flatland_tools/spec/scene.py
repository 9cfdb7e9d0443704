"""The scene specification: frozen, engine-free dataclasses in SI units.

Every field is validated on construction; an invalid value raises `SpecError`
naming the field path (e.g. ``tools[1].length``) and the valid range. After the
fields, `flatland_tools.spec.physical` checks the scene as a whole (a control step
and motors the solvers stay stable at, bodies inside the walls at reset, reach).

Conventions (shared by both backends and by ``world.py``):

* The arena is the rectangle ``[0, width] x [0, height]`` seen from above;
  ``y`` grows upwards, angles are counter-clockwise from ``+x`` in radians.
* Each arm link, tool and the target is one rigid body whose local frame has
  its origin at the body's centre and its ``x`` axis along its length.
* Joint angles: the shoulder angle is the absolute angle of the first link;
  elbow and wrist angles are relative to the previous link.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from flatland_tools.spec.errors import SpecError, short
from flatland_tools.spec.physical import MAX_CONTROL_DT, check_scene

__all__ = ["SpecError"]  # re-exported: the spec's one error type

Vec2 = tuple[float, float]
Colour = tuple[int, int, int]


MAX_NAME = 64
"""Longest arm, tool or scene name, characters."""


def _check_range(path: str, value: float, lo: float, hi: float, *, open_lo: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not _finite(value):
        raise SpecError(f"{path} must be a finite number, got {short(value)}")
    if (value <= lo if open_lo else value < lo) or value > hi:
        bracket = "(" if open_lo else "["
        raise SpecError(f"{path} must be in {bracket}{lo}, {hi}], got {short(value)}")


def _finite(value: float) -> bool:
    try:
        return math.isfinite(value)
    except OverflowError:  # an int too large for a float
        return False


def _check_name(path: str, value: str) -> None:
    if not isinstance(value, str) or not value.isidentifier() or len(value) > MAX_NAME:
        raise SpecError(f"{path} must be an identifier-like string of <= {MAX_NAME} characters, got {short(value)}")


def _check_positive(path: str, value: float) -> None:
    _check_range(path, value, 0.0, math.inf, open_lo=True)


def _check_vec(path: str, value: tuple, n: int) -> None:
    if not isinstance(value, tuple) or len(value) != n:
        raise SpecError(f"{path} must be a tuple of {n} numbers, got {short(value)}")
    for i, v in enumerate(value):
        _check_range(f"{path}[{i}]", v, -math.inf, math.inf)


def _check_colour(path: str, value: tuple) -> None:
    if not isinstance(value, tuple) or len(value) != 3:
        raise SpecError(f"{path} must be an (r, g, b) tuple, got {short(value)}")
    for i, c in enumerate(value):
        if isinstance(c, bool) or not isinstance(c, int) or not 0 <= c <= 255:
            raise SpecError(f"{path}[{i}] must be an integer in [0, 255], got {short(c)}")


@dataclass(frozen=True)
class Jitter:
    """Half-widths of the uniform randomisation of an initial pose."""

    x: float = 0.0
    """Half-width of the x offset, metres."""
    y: float = 0.0
    """Half-width of the y offset, metres."""
    angle: float = 0.0
    """Half-width of the angle offset, radians."""

    def validate(self, path: str) -> None:
        for name in ("x", "y", "angle"):
            _check_range(f"{path}.{name}", getattr(self, name), 0.0, 10.0)


@dataclass(frozen=True)
class ArenaSpec:
    """The walled rectangle the scene lives in."""

    width: float = 1.80
    """Inner width, metres."""
    height: float = 1.00
    """Inner height, metres."""
    wall_thickness: float = 0.02
    """Wall thickness, metres (walls lie outside the inner rectangle)."""

    def validate(self, path: str) -> None:
        _check_range(f"{path}.width", self.width, 0.1, 100.0)
        _check_range(f"{path}.height", self.height, 0.1, 100.0)
        _check_range(f"{path}.wall_thickness", self.wall_thickness, 0.001, 1.0)


@dataclass(frozen=True)
class ArmSpec:
    """A planar arm of three revolute joints whose base sits on the arena."""

    name: str = "left"
    """Unique name; the hand magnet is called ``"<name>.hand"``."""
    base: Vec2 = (0.55, 0.0)
    """Shoulder position, metres."""
    link_lengths: tuple[float, float, float] = (0.35, 0.25, 0.15)
    """Lengths of upper arm, forearm and hand links, metres."""
    link_masses: tuple[float, float, float] = (0.5, 0.4, 0.3)
    """Masses of the three links, kilograms."""
    link_width: float = 0.03
    """Link thickness, metres."""
    joint_lower: tuple[float, float, float] = (math.radians(10), math.radians(-165), math.radians(-165))
    """Lower joint limits, radians (shoulder absolute, elbow and wrist relative)."""
    joint_upper: tuple[float, float, float] = (math.radians(170), math.radians(165), math.radians(165))
    """Upper joint limits, radians."""
    initial_angles: tuple[float, float, float] = (math.radians(90), 0.0, 0.0)
    """Joint angles at reset, radians."""
    max_speed: float = 1.5
    """Joint speed for a command of 1, radians per second."""
    max_torque: float = 50.0
    """Motor torque limit, newton metres."""

    @property
    def reach(self) -> float:
        """Distance from the base to the fully stretched hand magnet, metres."""
        return float(sum(self.link_lengths))

    def validate(self, path: str) -> None:
        _check_name(f"{path}.name", self.name)
        _check_vec(f"{path}.base", self.base, 2)
        for key in ("link_lengths", "link_masses", "joint_lower", "joint_upper", "initial_angles"):
            _check_vec(f"{path}.{key}", getattr(self, key), 3)
        for i in range(3):
            _check_range(f"{path}.link_lengths[{i}]", self.link_lengths[i], 0.01, 10.0)
            _check_range(f"{path}.link_masses[{i}]", self.link_masses[i], 0.001, 1000.0)
            lo, hi = self.joint_lower[i], self.joint_upper[i]
            _check_range(f"{path}.joint_lower[{i}]", lo, -math.pi, math.pi)
            _check_range(f"{path}.joint_upper[{i}]", hi, lo, math.pi)
            _check_range(f"{path}.initial_angles[{i}]", self.initial_angles[i], lo, hi)
        _check_range(f"{path}.link_width", self.link_width, 0.001, 1.0)
        _check_range(f"{path}.max_speed", self.max_speed, 0.0, 100.0, open_lo=True)
        _check_range(f"{path}.max_torque", self.max_torque, 0.0, 1e4, open_lo=True)


@dataclass(frozen=True)
class ToolSpec:
    """A straight stick that can be picked up; magnets sit along its axis."""

    name: str = "stem"
    """Unique name; its magnets are called ``"<name>.<i>"``."""
    length: float = 0.35
    """Length, metres."""
    width: float = 0.03
    """Thickness, metres."""
    mass: float = 0.2
    """Mass, kilograms."""
    position: Vec2 = (0.22, 0.45)
    """Centre at reset (before jitter), metres."""
    angle: float = 0.0
    """Angle at reset (before jitter), radians."""
    magnets: tuple[float, ...] = (-0.5, 0.5)
    """Magnet positions along the axis as fractions of the length in [-0.5, 0.5]."""
    jitter: Jitter = field(default_factory=Jitter)
    """Randomisation of the initial pose."""

    def validate(self, path: str) -> None:
        _check_name(f"{path}.name", self.name)
        _check_range(f"{path}.length", self.length, 0.01, 10.0)
        _check_range(f"{path}.width", self.width, 0.001, 1.0)
        _check_range(f"{path}.mass", self.mass, 0.001, 1000.0)
        _check_vec(f"{path}.position", self.position, 2)
        _check_range(f"{path}.angle", self.angle, -2 * math.pi, 2 * math.pi)
        if not isinstance(self.magnets, tuple) or not 1 <= len(self.magnets) <= 8:
            raise SpecError(f"{path}.magnets must be a tuple of 1 to 8 fractions, got {short(self.magnets)}")
        for i, m in enumerate(self.magnets):
            _check_range(f"{path}.magnets[{i}]", m, -0.5, 0.5)
        if len(set(self.magnets)) != len(self.magnets):
            raise SpecError(f"{path}.magnets must be distinct, got {short(self.magnets)}")
        self.jitter.validate(f"{path}.jitter")


@dataclass(frozen=True)
class TargetSpec:
    """The red cube to be brought to the goal band."""

    size: float = 0.08
    """Side length, metres."""
    mass: float = 0.5
    """Mass, kilograms."""
    friction: float = 0.4
    """Coefficient of friction with the table (top-down friction), dimensionless."""
    position: Vec2 = (0.90, 0.84)
    """Centre at reset (before jitter), metres."""
    jitter: Jitter = field(default_factory=lambda: Jitter(x=0.10, y=0.02))
    """Randomisation of the initial pose."""
    needs_tool: bool = False
    """The target starts out of reach of every bare hand in every layout (checked), so a tool is needed."""

    def validate(self, path: str) -> None:
        _check_range(f"{path}.size", self.size, 0.005, 10.0)
        _check_range(f"{path}.mass", self.mass, 0.001, 1000.0)
        _check_range(f"{path}.friction", self.friction, 0.0, 10.0)
        _check_vec(f"{path}.position", self.position, 2)
        self.jitter.validate(f"{path}.jitter")
        if not isinstance(self.needs_tool, bool):
            raise SpecError(f"{path}.needs_tool must be true or false, got {short(self.needs_tool)}")


@dataclass(frozen=True)
class GoalSpec:
    """The goal band along the bottom wall: success when the target centre's y is below."""

    y_max: float = 0.15
    """Upper edge of the band, metres."""

    def validate(self, path: str) -> None:
        _check_range(f"{path}.y_max", self.y_max, 0.0, 100.0, open_lo=True)


@dataclass(frozen=True)
class MagnetRules:
    """The "special joints": which magnets weld when they touch."""

    radius: float = 0.02
    """Radius of every magnet disc, metres; two magnets touch when centres are < 2 radii apart."""
    hand_tool: bool = True
    """A hand magnet may weld to a tool magnet."""
    tool_tool: bool = True
    """Magnets of two different tools may weld."""
    release_separation: float = 2.0
    """After a release, the pair may not re-weld until its centres are this many radii apart."""

    def validate(self, path: str) -> None:
        _check_range(f"{path}.radius", self.radius, 0.001, 1.0)
        _check_range(f"{path}.release_separation", self.release_separation, 0.0, 100.0)
        for name in ("hand_tool", "tool_tool"):
            if not isinstance(getattr(self, name), bool):
                raise SpecError(f"{path}.{name} must be true or false, got {short(getattr(self, name))}")


@dataclass(frozen=True)
class PhysicsSpec:
    """Engine-neutral physics; substeps and solver iterations live in each backend's options."""

    control_dt: float = 0.1
    """Duration of one control step, seconds (at most 0.1: see `flatland_tools.spec.physical`)."""
    table_friction: float = 0.4
    """Coefficient of friction between tools/links and the table, dimensionless."""
    gravity: float = 9.81
    """Gravity (pulls bodies onto the table; sets top-down friction forces), m/s^2."""

    def validate(self, path: str) -> None:
        _check_range(f"{path}.control_dt", self.control_dt, 0.001, MAX_CONTROL_DT)
        _check_range(f"{path}.table_friction", self.table_friction, 0.0, 10.0)
        _check_range(f"{path}.gravity", self.gravity, 0.0, 1000.0)


@dataclass(frozen=True)
class RenderSpec:
    """Colours and default size of the schematic top-down image."""

    width: int = 360
    """Default frame width, pixels."""
    height: int = 200
    """Default frame height, pixels."""
    background: Colour = (255, 255, 255)
    wall: Colour = (0, 0, 0)
    arm: Colour = (40, 90, 220)
    tool: Colour = (30, 160, 60)
    target: Colour = (220, 30, 30)
    magnet: Colour = (250, 210, 0)
    goal: Colour = (235, 235, 235)

    def validate(self, path: str) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 8 <= value <= 4096:
                raise SpecError(f"{path}.{name} must be an integer in [8, 4096], got {short(value)}")
        for name in ("background", "wall", "arm", "tool", "target", "magnet", "goal"):
            _check_colour(f"{path}.{name}", getattr(self, name))


@dataclass(frozen=True)
class SceneSpec:
    """A whole scene: arena, arms, tools, target, goal, magnets, physics, rendering."""

    name: str = "paper_t_tool"
    arena: ArenaSpec = field(default_factory=ArenaSpec)
    arms: tuple[ArmSpec, ...] = ()
    tools: tuple[ToolSpec, ...] = ()
    target: TargetSpec = field(default_factory=TargetSpec)
    goal: GoalSpec = field(default_factory=GoalSpec)
    magnets: MagnetRules = field(default_factory=MagnetRules)
    physics: PhysicsSpec = field(default_factory=PhysicsSpec)
    render: RenderSpec = field(default_factory=RenderSpec)

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise `SpecError` naming the first invalid field (fields first, then the physics as a whole)."""
        self._check_types()
        self.arena.validate("arena")
        self._check_bodies()
        self.goal.validate("goal")
        if self.goal.y_max >= self.arena.height:
            raise SpecError(f"goal.y_max must be below arena.height={self.arena.height}, got {short(self.goal.y_max)}")
        self.magnets.validate("magnets")
        self.physics.validate("physics")
        self.render.validate("render")
        check_scene(self)

    def _check_types(self) -> None:
        if not isinstance(self.name, str) or not self.name or len(self.name) > 4 * MAX_NAME:
            raise SpecError(f"name must be a non-empty string of <= {4 * MAX_NAME} characters, got {short(self.name)}")
        if not isinstance(self.arms, tuple) or not 1 <= len(self.arms) <= 4:
            raise SpecError(f"arms must be a tuple of 1 to 4 ArmSpec, got {short(self.arms)}")
        if not isinstance(self.tools, tuple) or len(self.tools) > 8:
            raise SpecError(f"tools must be a tuple of at most 8 ToolSpec, got {short(self.tools)}")
        for key, cls in (("arms", ArmSpec), ("tools", ToolSpec)):
            for i, item in enumerate(getattr(self, key)):
                if not isinstance(item, cls):
                    raise SpecError(f"{key}[{i}] must be a {cls.__name__}, got {short(item)}")
        for key, cls in _PARTS:
            if not isinstance(getattr(self, key), cls):
                raise SpecError(f"{key} must be a {cls.__name__}, got {short(getattr(self, key))}")

    def _check_bodies(self) -> None:
        names: set[str] = {"target"}
        for key, items in (("arms", self.arms), ("tools", self.tools)):
            for i, item in enumerate(items):
                item.validate(f"{key}[{i}]")
                if item.name in names:
                    raise SpecError(f"{key}[{i}].name {item.name!r} is used twice")
                names.add(item.name)
                where, point = ("base", item.base) if key == "arms" else ("position", item.position)
                self._check_inside(f"{key}[{i}].{where}", point)
        self.target.validate("target")
        self._check_inside("target.position", self.target.position)

    def _check_inside(self, path: str, point: Vec2) -> None:
        x, y = point
        if not (0.0 <= x <= self.arena.width and 0.0 <= y <= self.arena.height):
            arena = f"[0, {self.arena.width}] x [0, {self.arena.height}]"
            raise SpecError(f"{path} must lie inside the arena {arena}, got {short(point)}")

    def arm(self, name: str) -> ArmSpec:
        """The arm called `name`."""
        for arm in self.arms:
            if arm.name == name:
                return arm
        raise KeyError(f"no arm {name!r}; arms are {[a.name for a in self.arms]}")

    def tool(self, name: str) -> ToolSpec:
        """The tool called `name`."""
        for tool in self.tools:
            if tool.name == name:
                return tool
        raise KeyError(f"no tool {name!r}; tools are {[t.name for t in self.tools]}")


_PARTS = (
    ("arena", ArenaSpec),
    ("target", TargetSpec),
    ("goal", GoalSpec),
    ("magnets", MagnetRules),
    ("physics", PhysicsSpec),
    ("render", RenderSpec),
)
SPEC_CLASSES = (Jitter, ArenaSpec, ArmSpec, ToolSpec, TargetSpec, GoalSpec, MagnetRules, PhysicsSpec, RenderSpec)


def field_names(cls: type) -> list[str]:
    """Names of the dataclass fields of `cls` (used by the serialiser's error messages)."""
    return [f.name for f in fields(cls)]
