"""Schematic top-down renderer: poses + spec geometry -> an RGB image, identical for every backend.

Frames are drawn on a reused offscreen pygame Surface directly at the requested size (or at a
multiple of it, then smooth-scaled down, with ``supersample``). No engine debug drawing is used.
"""

from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import numpy as np
import pygame

from flatland_tools.spec import layout
from flatland_tools.spec.scene import SceneSpec


class SchematicRenderer:
    """Draws a scene from body poses. ``render(poses)`` -> (height, width, 3) uint8.

    The drawing canvas covers the arena plus its walls; x and y are scaled independently, so any
    output size is allowed (84 x 84 squashes the 1.8 : 1 arena as the paper's resize did).
    """

    def __init__(
        self, spec: SceneSpec, width: int | None = None, height: int | None = None, supersample: int = 1
    ) -> None:
        self.spec = spec
        self.width = int(width or spec.render.width)
        self.height = int(height or spec.render.height)
        if self.width < 8 or self.height < 8:
            raise ValueError(f"image size must be at least 8 x 8 pixels, got {self.width} x {self.height}")
        if not isinstance(supersample, int) or not 1 <= supersample <= 8:
            raise ValueError(f"supersample must be an integer in [1, 8], got {supersample!r}")
        # supersample > 1 draws larger and smooth-scales down: softer edges, ~3x the cost at 84 x 84
        self._canvas_size = (self.width * supersample, self.height * supersample)
        self._canvas = pygame.Surface(self._canvas_size)
        self._out = (
            pygame.Surface((self.width, self.height)) if self._canvas_size != (self.width, self.height) else None
        )
        self._bodies = layout.bodies(spec)
        self._sites = layout.magnets(spec)
        self._site_rows = np.array([layout.body_index(spec)[m.body] for m in self._sites], dtype=int)
        self._site_offsets = np.array([m.offset for m in self._sites])
        half = np.array([[b.length / 2, b.width / 2] for b in self._bodies])
        corner_signs = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float)
        self._local_corners = half[:, None, :] * corner_signs[None, :, :]  # (n_bodies, 4, 2)
        colours = {"link": spec.render.arm, "tool": spec.render.tool, "target": spec.render.target}
        self._colours = [colours[b.kind] for b in self._bodies]
        t = spec.arena.wall_thickness
        self._origin = np.array([-t, -t])
        extent = np.array([spec.arena.width + 2 * t, spec.arena.height + 2 * t])
        self._scale = np.array(self._canvas_size, dtype=float) / extent
        self._magnet_size = tuple(max(2.0, d) for d in 2 * spec.magnets.radius * self._scale)
        self._magnet_rx, self._magnet_ry = self._magnet_size[0] / 2, self._magnet_size[1] / 2
        self._static = self._static_rects()

    def _to_pixels(self, points: np.ndarray) -> np.ndarray:
        """World points (..., 2) metres -> canvas pixels (..., 2), y flipped so up is up."""
        px = (points - self._origin) * self._scale
        return np.stack([px[..., 0], self._canvas_size[1] - px[..., 1]], axis=-1)

    def _static_rects(self) -> list[tuple[tuple[int, int, int], pygame.Rect]]:
        """Goal band and walls as (colour, pixel rect); filled each frame (faster than a blit)."""
        spec = self.spec
        w, h, t = spec.arena.width, spec.arena.height, spec.arena.wall_thickness
        boxes = [(spec.render.goal, (0.0, 0.0, w, spec.goal.y_max))]
        for box in ((-t, -t, w + t, 0), (-t, h, w + t, h + t), (-t, -t, 0, h + t), (w, -t, w + t, h + t)):
            boxes.append((spec.render.wall, box))
        rects = []
        for colour, (x0, y0, x1, y1) in boxes:
            (ax, ay), (bx, by) = self._to_pixels(np.array([[x0, y1], [x1, y0]]))
            rects.append((colour, pygame.Rect(round(ax), round(ay), max(1, round(bx - ax)), max(1, round(by - ay)))))
        return rects

    def render(self, poses: np.ndarray) -> np.ndarray:
        """Image of the scene at `poses` (n_bodies, 3), shape (height, width, 3) uint8."""
        surf = self._canvas
        surf.fill(self.spec.render.background)
        for colour, rect in self._static:
            surf.fill(colour, rect)
        c, s = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])
        lx, ly = self._local_corners[..., 0], self._local_corners[..., 1]
        sx, sy = self._scale
        px = (poses[:, 0:1] + c * lx - s * ly - self._origin[0]) * sx
        py = self._canvas_size[1] - (poses[:, 1:2] + s * lx + c * ly - self._origin[1]) * sy
        polygons = np.stack([px, py], axis=-1).tolist()
        draw_polygon = pygame.draw.polygon
        for colour, polygon in zip(self._colours, polygons, strict=True):
            draw_polygon(surf, colour, polygon)
        rows = poses[self._site_rows]
        mx = (rows[:, 0] + self._site_offsets * np.cos(rows[:, 2]) - self._origin[0]) * sx - self._magnet_rx
        my = self._canvas_size[1] - (rows[:, 1] + self._site_offsets * np.sin(rows[:, 2]) - self._origin[1]) * sy
        magnet, (w, h) = self.spec.render.magnet, self._magnet_size
        for x, y in zip(mx.tolist(), (my - self._magnet_ry).tolist(), strict=True):
            pygame.draw.ellipse(surf, magnet, (x, y, w, h))
        if self._out is not None:
            pygame.transform.smoothscale(surf, (self.width, self.height), self._out)
            surf = self._out
        return np.frombuffer(pygame.image.tobytes(surf, "RGB"), np.uint8).reshape(self.height, self.width, 3)


class HumanWindow:
    """A pygame window that shows frames (for ``render_mode="human"``)."""

    def __init__(self, width: int, height: int, title: str = "flatland_tools") -> None:
        pygame.display.init()
        self._screen = pygame.display.set_mode((width, height))
        pygame.display.set_caption(title)
        self._clock = pygame.time.Clock()

    def show(self, frame: np.ndarray, fps: float) -> None:
        pygame.event.pump()
        surf = pygame.image.frombuffer(np.ascontiguousarray(frame).tobytes(), frame.shape[1::-1], "RGB")
        self._screen.blit(surf, (0, 0))
        pygame.display.flip()
        self._clock.tick(fps)

    def close(self) -> None:
        pygame.display.quit()
