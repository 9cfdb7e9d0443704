"""The PyBullet backend's camera: a top-down TinyRenderer image with flat colours, magnet discs on
visual-only marker bodies, and the table and goal band painted where no body is seen.

A mixin of `PybulletBackend`: its methods read the attributes `PybulletBackend.__init__` and
`_build` set (``spec``, ``_p``, ``_camera``, ``_floors``, ``_markers``, ``_magnets``, ``_poses``, ``_heights``)."""

from __future__ import annotations

import numpy as np
import pybullet as p

from flatland_tools.backends.pybullet import shapes
from flatland_tools.backends.pybullet.client import NO_ROTATION


class CameraMixin:
    """Top-down rendering for `PybulletBackend` (see the module docstring)."""

    # -- camera ---------------------------------------------------------------------------------

    def render_native(self, width: int, height: int) -> np.ndarray:
        """Top-down TinyRenderer image of the arena and its walls, (height, width, 3) uint8.

        The camera looks straight down from far away through a narrow frustum whose footprint on the
        table is exactly the outer wall rectangle (TinyRenderer draws nothing with an orthographic
        matrix); at that distance the arm plane's perspective scale differs by < 0.5 %. Pixels that
        show no body (depth = far plane) get the table's colours: the spec's background and goal band.
        """
        if self._camera is None:
            self._camera = self._camera_matrices()
        view, projection = self._camera
        self._place_markers()
        _, _, rgba, depth, _ = self._p.getCameraImage(
            int(width),
            int(height),
            viewMatrix=view,
            projectionMatrix=projection,
            shadow=0,
            lightAmbientCoeff=1.0,  # flat colours: exactly the spec's
            lightDiffuseCoeff=0.0,
            lightSpecularCoeff=0.0,
            renderer=p.ER_TINY_RENDERER,
            flags=p.ER_NO_SEGMENTATION_MASK,
        )
        rgb = np.reshape(rgba, (height, width, 4))[:, :, :3]
        table = np.reshape(depth, (height, width, 1)) >= 1.0
        return np.where(table, self._floor(int(width), int(height)), rgb).astype(np.uint8)

    def _place_markers(self) -> None:
        """Move a yellow disc over every magnet. Markers are static bodies with a visual only (no
        collision, no mass), so they never touch the physics; they are made at the first frame after a
        build, as single mesh visuals (TinyRenderer tessellates spheres and cylinders slowly, and leaks
        memory on meshes inside visual arrays)."""
        c, positions = self._p, self._magnet_positions(self._poses)
        if not self._markers:
            vertices, indices = shapes.disc_vertices(self.spec.magnets.radius)
            rgba = shapes.rgba(self.spec.render.magnet)
            for _ in self._magnets:
                disc = c.createVisualShape(p.GEOM_MESH, vertices=vertices, indices=indices, rgbaColor=rgba)
                self._markers.append(
                    c.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=disc)
                )
        for site, marker, (x, y) in zip(self._magnets, self._markers, positions, strict=True):
            info = self._bodies_info[self._body_index[site.body]]
            top = (
                self.body_height(site.body) + (info.width if info.kind == "link" else 2 * self._heights[site.body]) / 2
            )
            c.resetBasePositionAndOrientation(marker, (float(x), float(y), top + 0.001), NO_ROTATION)

    def _floor(self, width: int, height: int) -> np.ndarray:
        """The bare table as the camera sees it: background with the goal band, (height, width, 3) uint8."""
        if (width, height) in self._floors:
            return self._floors[width, height]
        arena, colours = self.spec.arena, self.spec.render
        t = arena.wall_thickness
        x = -t + (np.arange(width) + 0.5) * (arena.width + 2 * t) / width
        y = arena.height + t - (np.arange(height) + 0.5) * (arena.height + 2 * t) / height  # row 0 on top
        goal = (
            (y[:, None] < self.spec.goal.y_max)
            & (y[:, None] >= 0.0)
            & (x[None, :] >= 0.0)
            & (x[None, :] <= arena.width)
        )
        floor = np.empty((height, width, 3), dtype=np.uint8)
        floor[:] = colours.background
        floor[goal] = colours.goal
        self._floors[width, height] = floor
        return floor

    def _camera_matrices(self) -> tuple[list[float], list[float]]:
        arena = self.spec.arena
        t = arena.wall_thickness
        cx, cy = arena.width / 2, arena.height / 2
        distance = 20.0 * max(arena.width, arena.height)
        near, far = distance - 1.0, distance + 1.0
        view = p.computeViewMatrix([cx, cy, distance], [cx, cy, 0.0], [0.0, 1.0, 0.0])
        sx, sy = (cx + t) * near / distance, (cy + t) * near / distance  # footprint at z = 0
        projection = p.computeProjectionMatrix(-sx, sx, -sy, sy, near, far)
        return list(view), list(projection)
