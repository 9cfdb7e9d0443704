"""Engine-free scene description: dataclasses, presets, serialisation, sampling, kinematics."""

from flatland_tools.spec.presets import PRESETS, paper_t_tool, resolve_scene, single_stick
from flatland_tools.spec.sampling import Layout, nominal_layout, sample_layout
from flatland_tools.spec.scene import (
    ArenaSpec,
    ArmSpec,
    GoalSpec,
    Jitter,
    MagnetRules,
    PhysicsSpec,
    RenderSpec,
    SceneSpec,
    SpecError,
    TargetSpec,
    ToolSpec,
)
from flatland_tools.spec.serialize import SCHEMA_VERSION, dumps, load, loads, save

__all__ = [
    "PRESETS",
    "SCHEMA_VERSION",
    "ArenaSpec",
    "ArmSpec",
    "GoalSpec",
    "Jitter",
    "Layout",
    "MagnetRules",
    "PhysicsSpec",
    "RenderSpec",
    "SceneSpec",
    "SpecError",
    "TargetSpec",
    "ToolSpec",
    "dumps",
    "load",
    "loads",
    "nominal_layout",
    "paper_t_tool",
    "resolve_scene",
    "sample_layout",
    "save",
    "single_stick",
]
