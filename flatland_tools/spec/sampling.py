"""Randomised initial layouts of a scene, drawn from a numpy `Generator`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flatland_tools.spec.scene import SceneSpec


@dataclass(frozen=True)
class Layout:
    """Initial poses of the free bodies: name -> (x, y, angle) in metres and radians."""

    poses: dict[str, tuple[float, float, float]]


def nominal_layout(spec: SceneSpec) -> Layout:
    """The layout with every jitter at zero."""
    poses = {t.name: (t.position[0], t.position[1], t.angle) for t in spec.tools}
    poses["target"] = (spec.target.position[0], spec.target.position[1], 0.0)
    return Layout(poses)


def sample_layout(spec: SceneSpec, rng: np.random.Generator) -> Layout:
    """Draw tool and target poses uniformly within their jitter half-widths, clipped inside the arena."""
    poses: dict[str, tuple[float, float, float]] = {}
    items = [(t.name, t.position, t.angle, t.jitter) for t in spec.tools]
    items.append(("target", spec.target.position, 0.0, spec.target.jitter))
    for name, (x, y), angle, jitter in items:
        dx, dy, da = rng.uniform(-1.0, 1.0, size=3) * (jitter.x, jitter.y, jitter.angle)
        poses[name] = (
            float(np.clip(x + dx, 0.0, spec.arena.width)),
            float(np.clip(y + dy, 0.0, spec.arena.height)),
            float(angle + da),
        )
    return Layout(poses)
