"""Reading the PyBullet world back as planar state: joint angles and rates, body poses (links by
forward kinematics) and velocities, cached after every step.

A mixin of `PybulletBackend`: its methods read the attributes `PybulletBackend.__init__` and
`_build` set (``spec``, ``_p``, ``_arm_ids``, ``_free_ids``, ``_free_rows``, ``_link_lengths``, ``_arm_bases``)."""

from __future__ import annotations

import numpy as np

from flatland_tools.backends.pybullet import shapes


class ReadsMixin:
    """Cached planar reads of the engine for `PybulletBackend` (see the module docstring)."""

    # -- reads ----------------------------------------------------------------------------------

    def _sample(self) -> list[float]:
        """The planar configuration: every arm's 3 joint angles, then (x, y, yaw) of each free body."""
        c = self._p
        config = [s[0] for body in self._arm_ids for s in c.getJointStates(body, [0, 1, 2])]
        for body in self._free_ids:
            position, orientation = c.getBasePositionAndOrientation(body)
            config += (position[0], position[1], shapes.yaw(orientation))
        return config

    def _poses_of(self, configs: np.ndarray) -> np.ndarray:
        """Planar poses (K, n_bodies, 3) of K configurations (K, n_config); links by forward kinematics."""
        k, n_arms = len(configs), len(self.spec.arms)
        absolute = np.cumsum(configs[:, : 3 * n_arms].reshape(k, n_arms, 3), axis=2)
        segments = self._link_lengths[None, :, :, None] * np.stack([np.cos(absolute), np.sin(absolute)], axis=3)
        centres = self._arm_bases[None, :, None, :] + np.cumsum(segments, axis=2) - segments / 2
        links = np.concatenate([centres, absolute[..., None]], axis=3).reshape(k, 3 * n_arms, 3)
        return np.concatenate([links, configs[:, 3 * n_arms :].reshape(k, -1, 3)], axis=1)

    def _read(self) -> None:
        """Refresh every cached read (configuration, joint states, poses, velocities) from the engine."""
        config = self._sample()
        self._seat_reads(config, self._poses_of(np.array([config]))[0])

    def _seat_reads(self, config: list[float], poses: np.ndarray) -> None:
        """Cache the current configuration and poses, and read joint rates and body velocities."""
        c, n_arms = self._p, len(self.spec.arms)
        self._config, self._poses = config, poses
        self._angles = np.array(config[: 3 * n_arms])
        self._rates = np.array([s[1] for body in self._arm_ids for s in c.getJointStates(body, [0, 1, 2])])
        velocities = np.empty_like(poses)
        velocities[: 3 * n_arms] = self._link_velocities(poses[: 3 * n_arms], self._rates)
        for body, row in zip(self._free_ids, self._free_rows, strict=True):
            linear, angular = c.getBaseVelocity(body)
            velocities[row] = (linear[0], linear[1], angular[2])
        self._velocities = velocities

    def _link_velocities(self, poses: np.ndarray, rates: np.ndarray) -> np.ndarray:
        """Velocities (vx, vy, omega) of the link centres, (3 n_arms, 3), from their poses and joint rates."""
        n_arms = len(self.spec.arms)
        poses, rates = poses.reshape(n_arms, 3, 3), rates.reshape(n_arms, 3)
        heading = np.stack([np.cos(poses[..., 2]), np.sin(poses[..., 2])], axis=-1)
        joints = poses[..., :2] - 0.5 * self._link_lengths[..., None] * heading  # joint i starts link i
        lever = poses[:, :, None, :2] - joints[:, None, :, :]  # (arm, link i, joint j, xy)
        weights = np.tril(np.ones((3, 3)))[None] * rates[:, None, :]  # joint j moves link i when j <= i
        vx = -np.sum(weights * lever[..., 1], axis=2)
        vy = np.sum(weights * lever[..., 0], axis=2)
        return np.stack([vx, vy, np.cumsum(rates, axis=1)], axis=-1).reshape(3 * n_arms, 3)

    def body_poses(self) -> np.ndarray:
        return self._poses.copy()

    def body_velocities(self) -> np.ndarray:
        return self._velocities.copy()

    def joint_states(self) -> tuple[np.ndarray, np.ndarray]:
        return self._angles.copy(), self._rates.copy()
