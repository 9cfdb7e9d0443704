"""Macro-steps, named once: bring two salient objects together (`PAIR`), bring the target home
(`GOAL`), or release a hand (`RELEASE`); the scene's salient objects and its macro-step list.

The world (`flatland_tools.world.World`) tests their success; the manager picks among them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flatland_tools.spec import layout
from flatland_tools.spec.scene import SceneSpec

PAIR, GOAL, RELEASE = "pair", "goal", "release"


@dataclass(frozen=True)
class MacroStep:
    """One macro-step: bring two salient objects together, bring the target home, or release a hand."""

    kind: str
    """`PAIR`, `GOAL` or `RELEASE`."""
    a: str = ""
    """First salient object (PAIR) or the arm to release (RELEASE)."""
    b: str = ""
    """Second salient object (PAIR)."""

    @property
    def label(self) -> str:
        if self.kind == PAIR:
            return f"{self.a} -> {self.b}"
        if self.kind == GOAL:
            return "target -> goal"
        return f"release {self.a}"


def salient_names(spec: SceneSpec) -> tuple[str, ...]:
    """Every magnet (hands first) and then ``"target"``."""
    return (*tuple(m.name for m in layout.magnets(spec)), "target")


def macro_steps(spec: SceneSpec) -> tuple[MacroStep, ...]:
    """All pairs of salient objects, then target-to-goal, then one release per arm (31 for the paper)."""
    names = salient_names(spec)
    steps = [MacroStep(PAIR, a, b) for i, a in enumerate(names) for b in names[i + 1 :]]
    steps.append(MacroStep(GOAL))
    steps.extend(MacroStep(RELEASE, arm.name) for arm in spec.arms)
    return tuple(steps)


def resolve_macro_step(steps: tuple[MacroStep, ...], key: int | str | MacroStep | tuple[str, str]) -> MacroStep:
    """Find a macro-step by index, label (``"right.hand -> crossbar.0"``), name pair, or value."""
    if isinstance(key, MacroStep):
        if key in steps:
            return key
        flipped = MacroStep(key.kind, key.b, key.a)
        if flipped in steps:
            return flipped
    elif isinstance(key, int | np.integer) and not isinstance(key, bool):
        if 0 <= key < len(steps):
            return steps[int(key)]
        raise ValueError(f"macro-step index {key} out of range [0, {len(steps) - 1}]")
    elif isinstance(key, tuple) and len(key) == 2:
        return resolve_macro_step(steps, MacroStep(PAIR, *key))
    elif isinstance(key, str):
        for step in steps:
            if step.label == key or (step.kind == PAIR and f"{step.b} -> {step.a}" == key):
                return step
    labels = [s.label for s in steps]
    raise ValueError(f"unknown macro-step {key!r}; valid macro-steps are {labels}")
