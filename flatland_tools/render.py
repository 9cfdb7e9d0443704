"""Schematic top-down renderer: poses + spec geometry -> an RGB image, identical for every backend.

Frames are drawn on a reused offscreen pygame Surface directly at the requested size (or at a
multiple of it, then smooth-scaled down, with ``supersample``). No engine debug drawing is used.

Speed (84 x 84, ~25 us a frame): the static layer (background, goal band, walls) is drawn once into
a numpy array; each frame copies it into the canvas, whose pixels *are* a numpy array (a Surface
made with ``pygame.image.frombuffer``), draws only the moving bodies and the magnets with
numpy-batched vertices, and returns a copy of that array (no ``tobytes``).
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
        self._out: pygame.Surface | None = None
        if supersample == 1:  # the canvas draws straight into this array (rows, columns, RGB)
            self._pixels = np.zeros((self.height, self.width, 3), np.uint8)
            self._canvas = pygame.image.frombuffer(self._pixels, self._canvas_size, "RGB")
        else:  # smoothscale wants a 32-bit Surface
            self._canvas = pygame.Surface(self._canvas_size)
            self._out = pygame.Surface((self.width, self.height))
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
        self._rows, self._maps = self._vertex_maps()
        self._static = self._static_layer()

    def _to_pixels(self, points: np.ndarray) -> np.ndarray:
        """World points (..., 2) metres -> canvas pixels (..., 2), y flipped so up is up."""
        px = (points - self._origin) * self._scale
        return np.stack([px[..., 0], self._canvas_size[1] - px[..., 1]], axis=-1)

    def _vertex_maps(self) -> tuple[np.ndarray, np.ndarray]:
        """Every pixel coordinate drawn per frame is linear in its body's (x, y, cos, sin, 1): body
        rows (n_bodies + n_magnets,) and maps (n_bodies + n_magnets, 8, 5) such that
        ``maps[k] @ features[rows[k]]`` gives a body's 4 corners (x0, y0, ..., x3, y3), or a magnet's
        ellipse rectangle origin (x, y, then zeros), in canvas pixels."""
        sx, sy = self._scale
        ox, oy = self._origin
        top = self._canvas_size[1]
        n, m = len(self._bodies), len(self._sites)
        maps = np.zeros((n + m, 8, 5))
        for k in range(4):
            lx, ly = self._local_corners[:, k, 0], self._local_corners[:, k, 1]
            maps[:n, 2 * k] = np.stack([np.full(n, sx), np.zeros(n), sx * lx, -sx * ly, np.full(n, -sx * ox)], axis=1)
            maps[:n, 2 * k + 1] = np.stack(
                [np.zeros(n), np.full(n, -sy), -sy * ly, -sy * lx, np.full(n, top + sy * oy)], axis=1
            )
        off = self._site_offsets
        maps[n:, 0] = np.stack(
            [np.full(m, sx), np.zeros(m), sx * off, np.zeros(m), np.full(m, -sx * ox - self._magnet_rx)], 1
        )
        maps[n:, 1] = np.stack(
            [np.zeros(m), np.full(m, -sy), np.zeros(m), -sy * off, np.full(m, top + sy * oy - self._magnet_ry)], 1
        )
        return np.concatenate([np.arange(n), self._site_rows]), maps

    def _static_rects(self) -> list[tuple[tuple[int, int, int], pygame.Rect]]:
        """Goal band and walls as (colour, pixel rect)."""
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

    def _static_layer(self) -> np.ndarray | pygame.Surface:
        """What never moves (background, goal band, walls), drawn once: a (rows, cols, 3) uint8
        array, or a Surface to blit when supersampling."""
        self._canvas.fill(self.spec.render.background)
        for colour, rect in self._static_rects():
            self._canvas.fill(colour, rect)
        return self._pixels.copy() if self._out is None else self._canvas.copy()

    def render(self, poses: np.ndarray) -> np.ndarray:
        """Image of the scene at `poses` (n_bodies, 3), shape (height, width, 3) uint8 (a new array)."""
        surf = self._canvas
        if self._out is None:
            np.copyto(self._pixels, self._static)
        else:
            surf.blit(self._static, (0, 0))
        features = np.empty((len(poses), 5))
        features[:, :2] = poses[:, :2]
        np.cos(poses[:, 2], out=features[:, 2])
        np.sin(poses[:, 2], out=features[:, 3])
        features[:, 4] = 1.0
        pixels = np.einsum("kij,kj->ki", self._maps, features[self._rows]).tolist()
        n = len(self._colours)
        draw_polygon = pygame.draw.polygon
        for colour, (x0, y0, x1, y1, x2, y2, x3, y3) in zip(self._colours, pixels[:n], strict=True):
            draw_polygon(surf, colour, ((x0, y0), (x1, y1), (x2, y2), (x3, y3)))
        magnet, (w, h) = self.spec.render.magnet, self._magnet_size
        draw_ellipse = pygame.draw.ellipse
        for row in pixels[n:]:
            draw_ellipse(surf, magnet, (row[0], row[1], w, h))
        if self._out is None:
            return self._pixels.copy()
        pygame.transform.smoothscale(surf, (self.width, self.height), self._out)
        return np.frombuffer(pygame.image.tobytes(self._out, "RGB"), np.uint8).reshape(self.height, self.width, 3)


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
