"""Names and local geometry derived from a `SceneSpec`, shared by every backend and the world.

Bodies come in a fixed order: for each arm its three links (``"<arm>.link0"`` ..
``"<arm>.link2"``), then the tools, then ``"target"``. Magnets come in a fixed
order too: one hand magnet per arm (``"<arm>.hand"``, at the tip of the last
link), then each tool's magnets (``"<tool>.<i>"``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

from flatland_tools.spec.scene import SceneSpec

HAND = "hand"
TOOL = "tool"


@dataclass(frozen=True)
class BodyInfo:
    """One rigid body: its name, what it is, and its extent in its local frame."""

    name: str
    kind: str
    """``"link"``, ``"tool"`` or ``"target"``."""
    length: float
    """Extent along local x, metres."""
    width: float
    """Extent along local y, metres."""
    mass: float
    """Kilograms."""
    owner: str
    """The arm or tool the body belongs to (``"target"`` for the target)."""


@dataclass(frozen=True)
class MagnetSite:
    """One magnet: which body carries it and where, in that body's local frame."""

    name: str
    kind: str
    """`HAND` or `TOOL`."""
    body: str
    """Name of the carrying body."""
    offset: float
    """Position along the body's local x axis, metres from its centre."""
    owner: str
    """The arm (for hands) or tool the magnet belongs to."""


@cache
def bodies(spec: SceneSpec) -> tuple[BodyInfo, ...]:
    """All bodies in the fixed order."""
    out: list[BodyInfo] = []
    for arm in spec.arms:
        for i, (length, mass) in enumerate(zip(arm.link_lengths, arm.link_masses, strict=True)):
            out.append(BodyInfo(f"{arm.name}.link{i}", "link", length, arm.link_width, mass, arm.name))
    for tool in spec.tools:
        out.append(BodyInfo(tool.name, "tool", tool.length, tool.width, tool.mass, tool.name))
    t = spec.target
    out.append(BodyInfo("target", "target", t.size, t.size, t.mass, "target"))
    return tuple(out)


@cache
def body_index(spec: SceneSpec) -> dict[str, int]:
    """Body name -> row in `bodies` (and in every pose array)."""
    return {b.name: i for i, b in enumerate(bodies(spec))}


@cache
def magnets(spec: SceneSpec) -> tuple[MagnetSite, ...]:
    """All magnets in the fixed order: hands first, then tool magnets."""
    out: list[MagnetSite] = []
    for arm in spec.arms:
        out.append(MagnetSite(f"{arm.name}.hand", HAND, f"{arm.name}.link2", arm.link_lengths[2] / 2, arm.name))
    for tool in spec.tools:
        for i, frac in enumerate(tool.magnets):
            out.append(MagnetSite(f"{tool.name}.{i}", TOOL, tool.name, frac * tool.length, tool.name))
    return tuple(out)


@cache
def magnet_index(spec: SceneSpec) -> dict[str, int]:
    """Magnet name -> row in `magnets`."""
    return {m.name: i for i, m in enumerate(magnets(spec))}


def compatible(spec: SceneSpec, a: MagnetSite, b: MagnetSite) -> bool:
    """Whether magnets `a` and `b` may weld under the spec's magnet rules."""
    if a.owner == b.owner:
        return False
    kinds = {a.kind, b.kind}
    if kinds == {HAND, TOOL}:
        return spec.magnets.hand_tool
    if kinds == {TOOL}:
        return spec.magnets.tool_tool
    return False


@cache
def compatible_pairs(spec: SceneSpec) -> tuple[tuple[str, str], ...]:
    """Every unordered pair of magnets that may weld, in site order; each pair's names sorted."""
    sites = magnets(spec)
    return tuple(
        (min(a.name, b.name), max(a.name, b.name))
        for i, a in enumerate(sites)
        for b in sites[i + 1 :]
        if compatible(spec, a, b)
    )
