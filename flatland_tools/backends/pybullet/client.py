"""The PyBullet physics client of `backend` (`_Client`, one per backend) and the engine
constants its modules share: collision groups and the identity quaternion."""

from __future__ import annotations

import functools
import os
import warnings
from typing import Any

import pybullet as p

# collision groups (bit masks)
WALL, LINK, TOOL, TARGET, TABLE = 1, 2, 4, 8, 16
NO_ROTATION = (0.0, 0.0, 0.0, 1.0)


class _Client:
    """One PyBullet physics client: ``client.f(...)`` calls ``pybullet.f(..., physicsClientId=id)``."""

    def __init__(self, gui: bool) -> None:
        mode = p.DIRECT
        if gui:
            if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
                mode = p.GUI
            else:
                warnings.warn("PybulletOptions(gui=True) but no display: running DIRECT", stacklevel=3)
        self.id: int = p.connect(mode)
        if self.id < 0:
            raise RuntimeError("could not connect to a PyBullet physics server")
        self.gui = mode == p.GUI

    def __getattr__(self, name: str) -> Any:
        fn = functools.partial(getattr(p, name), physicsClientId=self.id)
        setattr(self, name, fn)  # bind once; later lookups skip __getattr__
        return fn
