"""Built-in scenes, and `resolve_scene` which accepts a preset name, a scene file or a `SceneSpec`."""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path

from flatland_tools.spec.scene import ArenaSpec, ArmSpec, Jitter, RenderSpec, SceneSpec, SpecError, TargetSpec, ToolSpec
from flatland_tools.spec.serialize import load

DEG = math.pi / 180


def paper_t_tool() -> SceneSpec:
    """The paper's Fig. 1: two arms at the bottom, a two-joint tool (stem) on the left, a
    three-joint tool (crossbar) on the right, the target near the top out of bare reach."""
    arms = (
        ArmSpec(name="left", base=(0.45, 0.0), initial_angles=(120 * DEG, -60 * DEG, -30 * DEG)),
        ArmSpec(name="right", base=(1.35, 0.0), initial_angles=(60 * DEG, 60 * DEG, 30 * DEG)),
    )
    tools = (
        ToolSpec(
            name="stem",
            length=0.35,
            position=(0.22, 0.45),
            angle=0.0,
            magnets=(-0.5, 0.5),
            jitter=Jitter(x=0.03, y=0.05, angle=20 * DEG),
        ),
        ToolSpec(
            name="crossbar",
            length=0.40,
            position=(1.65, 0.45),
            angle=90 * DEG,
            magnets=(-0.5, 0.0, 0.5),
            jitter=Jitter(x=0.03, y=0.05, angle=20 * DEG),
        ),
    )
    target = TargetSpec(size=0.08, mass=0.5, position=(0.90, 0.99), jitter=Jitter(x=0.05, y=0.003), needs_tool=True)
    # The arena is taller than the paper's 1.8 : 1 so that the target sits under the top wall where
    # only the T (held 0.35 m below its crossbar) can hook it; frames keep the arena's aspect.
    arena = ArenaSpec(height=1.10)
    render = RenderSpec(width=360, height=220)
    return SceneSpec(name="paper_t_tool", arena=arena, arms=arms, tools=tools, target=target, render=render)


def single_stick() -> SceneSpec:
    """The paper's earlier task: one arm, one stick, a target out of bare reach."""
    arms = (ArmSpec(name="arm", base=(0.90, 0.0), initial_angles=(90 * DEG, 0.0, 0.0)),)
    tools = (
        ToolSpec(
            name="stick",
            length=0.40,
            position=(0.45, 0.40),
            angle=90 * DEG,
            magnets=(-0.5, 0.5),
            jitter=Jitter(x=0.03, y=0.05, angle=15 * DEG),
        ),
    )
    target = TargetSpec(position=(0.90, 0.86), jitter=Jitter(x=0.15, y=0.02), needs_tool=True)
    return SceneSpec(name="single_stick", arms=arms, tools=tools, target=target)


PRESETS: dict[str, Callable[[], SceneSpec]] = {"paper_t_tool": paper_t_tool, "single_stick": single_stick}


def resolve_scene(scene: str | os.PathLike[str] | SceneSpec | None) -> SceneSpec:
    """A `SceneSpec` from a preset name, a ``.json``/``.toml`` file path, or a spec (``None``: the paper's)."""
    if scene is None:
        return paper_t_tool()
    if isinstance(scene, SceneSpec):
        return scene
    text = os.fspath(scene)
    if text in PRESETS:
        return PRESETS[text]()
    if Path(text).suffix.lower() in (".json", ".toml"):
        return load(text)
    raise SpecError(f"unknown scene {text!r}: give a preset name {sorted(PRESETS)} or a .json/.toml scene file")
