"""The schematic renderer's cached static layer and batched vertices draw what a full redraw of
every layer draws, and every frame is a new array."""

from __future__ import annotations

import numpy as np
import pygame
import pytest

from flatland_tools.render import SchematicRenderer
from flatland_tools.spec import paper_t_tool
from flatland_tools.world import World

SPEC = paper_t_tool()


def full_redraw(renderer: SchematicRenderer, poses: np.ndarray) -> np.ndarray:
    """The frame drawn from scratch on a plain 32-bit Surface: background, static rects, bodies, magnets."""
    surf = pygame.Surface(renderer._canvas_size)
    surf.fill(SPEC.render.background)
    for colour, rect in renderer._static_rects():
        surf.fill(colour, rect)
    c, s = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])
    lx, ly = renderer._local_corners[..., 0], renderer._local_corners[..., 1]
    (sx, sy), (ox, oy), top = renderer._scale, renderer._origin, renderer._canvas_size[1]
    px = (poses[:, 0:1] + c * lx - s * ly - ox) * sx
    py = top - (poses[:, 1:2] + s * lx + c * ly - oy) * sy
    for colour, polygon in zip(renderer._colours, np.stack([px, py], axis=-1).tolist(), strict=True):
        pygame.draw.polygon(surf, colour, polygon)
    rows = poses[renderer._site_rows]
    mx = (rows[:, 0] + renderer._site_offsets * np.cos(rows[:, 2]) - ox) * sx - renderer._magnet_rx
    my = top - (rows[:, 1] + renderer._site_offsets * np.sin(rows[:, 2]) - oy) * sy - renderer._magnet_ry
    w, h = renderer._magnet_size
    for x, y in zip(mx.tolist(), my.tolist(), strict=True):
        pygame.draw.ellipse(surf, SPEC.render.magnet, (x, y, w, h))
    if renderer._out is not None:
        small = pygame.Surface((renderer.width, renderer.height))
        pygame.transform.smoothscale(surf, (renderer.width, renderer.height), small)
        surf = small
    return np.frombuffer(pygame.image.tobytes(surf, "RGB"), np.uint8).reshape(renderer.height, renderer.width, 3)


def moving_poses(n: int, seed: int = 0) -> list[np.ndarray]:
    world, rng, out = World(SPEC), np.random.default_rng(seed), []
    for _ in range(n):
        world.reset(rng)
        for _ in range(int(rng.integers(0, 15))):
            world.step(rng.uniform(-1.0, 1.0, 6))
        out.append(world.body_poses().copy())
    world.close()
    return out


@pytest.mark.parametrize(("width", "height", "supersample"), [(84, 84, 1), (360, 220, 1), (84, 84, 2), (40, 30, 1)])
def test_frames_equal_a_full_redraw(width: int, height: int, supersample: int) -> None:
    renderer = SchematicRenderer(SPEC, width, height, supersample)
    for poses in moving_poses(30):
        frame = renderer.render(poses)
        assert frame.shape == (height, width, 3) and frame.dtype == np.uint8
        differ = np.any(frame != full_redraw(renderer, poses), axis=-1).sum()
        assert differ <= 2  # pixels; rounding of a vertex exactly on a pixel edge may differ


def test_every_frame_is_a_new_array() -> None:
    renderer = SchematicRenderer(SPEC, 84, 84)
    first, second = moving_poses(2)
    a = renderer.render(first)
    kept = a.copy()
    b = renderer.render(second)
    assert a is not b and np.array_equal(a, kept)
    assert not np.array_equal(a, b)
