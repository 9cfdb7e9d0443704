"""PyBullet shape helpers for `backend`: yaw quaternions, colours, box inertia, compound
shapes (`Parts`) and the magnet discs' triangle fan. No world state lives here."""

from __future__ import annotations

import functools
import math
from typing import Any

import pybullet as p

from flatland_tools.spec.scene import Colour

__all__ = ["Parts", "box_inertia", "disc_vertices", "rgba", "yaw", "yaw_quaternion"]


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of a rotation by `yaw` radians about +z."""
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


def yaw(q: tuple[float, float, float, float]) -> float:
    """Yaw (rotation about +z, radians) of a quaternion (x, y, z, w)."""
    x, y, z, w = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def rgba(colour: Colour) -> list[float]:
    return [colour[0] / 255, colour[1] / 255, colour[2] / 255, 1.0]


def box_inertia(mass: float, sx: float, sy: float, sz: float) -> list[float]:
    """Principal moments of a solid box of sides sx, sy, sz metres, kg m^2."""
    return [mass * (sy * sy + sz * sz) / 12, mass * (sx * sx + sz * sz) / 12, mass * (sx * sx + sy * sy) / 12]


class Parts:
    """The child shapes of one compound collision or visual shape, in the body's frame (metres)."""

    def __init__(self) -> None:
        self.kinds: list[int] = []
        self.halves: list[list[float]] = []
        self.radii: list[float] = []
        self.lengths: list[float] = []
        self.frames: list[list[float]] = []
        self.colours: list[list[float]] = []

    def _add(self, kind: int, frame: list[float], colour: Colour, **shape: Any) -> None:
        self.kinds.append(kind)
        self.halves.append(shape.get("half", [0.0, 0.0, 0.0]))
        self.radii.append(shape.get("radius", 0.0))
        self.lengths.append(shape.get("length", 0.0))
        self.frames.append(frame)
        self.colours.append(rgba(colour))

    def box(self, half: list[float], frame: list[float], colour: Colour) -> None:
        self._add(p.GEOM_BOX, frame, colour, half=half)

    def sphere(self, radius: float, frame: list[float], colour: Colour) -> None:
        self._add(p.GEOM_SPHERE, frame, colour, radius=radius)

    def cylinder(self, radius: float, length: float, frame: list[float], colour: Colour) -> None:
        """A cylinder about z."""
        self._add(p.GEOM_CYLINDER, frame, colour, radius=radius, length=length)

    def collision_args(self) -> dict[str, Any]:
        return dict(
            shapeTypes=self.kinds,
            halfExtents=self.halves,
            radii=self.radii,
            lengths=self.lengths,
            collisionFramePositions=self.frames,
        )

    def visual_args(self) -> dict[str, Any]:
        return dict(
            shapeTypes=self.kinds,
            halfExtents=self.halves,
            radii=self.radii,
            lengths=self.lengths,
            visualFramePositions=self.frames,
            rgbaColors=self.colours,
        )


@functools.cache
def disc_vertices(radius: float, sides: int = 24) -> tuple[list[list[float]], list[int]]:
    """A flat disc facing +z as a triangle fan: vertices (metres) and triangle indices.

    Cached, and never to be mutated: ``createVisualShape`` keeps a reference to every item of the
    lists it is given (pybullet 3.2.7), so fresh lists each build would leak ~4 KB a frame.
    """
    vertices = [[0.0, 0.0, 0.0]]
    vertices += [
        [radius * math.cos(2 * math.pi * k / sides), radius * math.sin(2 * math.pi * k / sides), 0.0]
        for k in range(sides)
    ]
    indices = [i for k in range(sides) for i in (0, 1 + k, 1 + (k + 1) % sides)]
    return vertices, indices
