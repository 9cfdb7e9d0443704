"""Running the oracle: the `ManagerEnv` worker adapter, one macro-step to success, the T plan and
the single-stick baselines grouped by the paper's sub-tasks."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flatland_tools.macro_steps import GOAL, PAIR, RELEASE, MacroStep, salient_names
from flatland_tools.oracle.controller import Oracle
from flatland_tools.oracle.kinematics import _unit
from flatland_tools.spec.scene import SceneSpec
from flatland_tools.world import World

# -- running macro-steps and plans --------------------------------------------------------------------


class OracleWorker:
    """The oracle as a `ManagerEnv` worker policy (``begin`` / ``act``)."""

    def __init__(self, world: World) -> None:
        self.oracle = Oracle(world)

    def begin(self, world: World, step: MacroStep) -> None:
        if world is not self.oracle.world:
            self.oracle = Oracle(world)
        self.oracle.reset()

    def act(self, world: World, step: MacroStep, observe: object = None) -> np.ndarray:
        if world is not self.oracle.world:
            self.begin(world, step)
        return self.oracle.act(step)


def run_macro_step(
    world: World, step: MacroStep, max_steps: int = 300, oracle: Oracle | None = None
) -> tuple[bool, int]:
    """Run `step` with the oracle until it succeeds or `max_steps` control steps pass.

    Returns (success, control steps taken); a RELEASE takes no control step.
    """
    if step.kind == RELEASE:
        world.release(step.a)
        return world.success(step), 0
    oracle = oracle or Oracle(world)
    oracle.reset()
    for n in range(max_steps):
        if world.success(step):
            return True, n
        world.step(oracle.act(step))
    return world.success(step), max_steps


def _ordered(spec: SceneSpec, a: str, b: str) -> MacroStep:
    names = salient_names(spec)
    first, second = sorted((a, b), key=names.index)
    return MacroStep(PAIR, first, second)


def _nearest_end(spec: SceneSpec, tool_name: str, point: tuple[float, float]) -> tuple[str, str]:
    """(end magnet nearest `point`, the other end) of a tool at its nominal pose."""
    tool = spec.tool(tool_name)
    ends = [i for i, f in enumerate(tool.magnets) if abs(f) == max(abs(g) for g in tool.magnets)]
    centre, axis = np.array(tool.position), _unit(tool.angle)
    dist = [np.linalg.norm(centre + tool.magnets[i] * tool.length * axis - np.array(point)) for i in ends]
    order = [ends[k] for k in np.argsort(dist)]
    return f"{tool_name}.{order[0]}", f"{tool_name}.{order[-1]}"


def _t_parts(spec: SceneSpec) -> tuple[str, str, str, str]:
    """(stem tool, crossbar tool, stem's arm, crossbar's arm) of a T scene."""
    stems = [t for t in spec.tools if len(t.magnets) == 2]
    bars = [t for t in spec.tools if 0.0 in t.magnets]
    if not stems or not bars or len(spec.arms) < 2:
        raise ValueError("a T plan needs a two-magnet tool, a tool with a middle magnet and two arms")
    stem, bar = stems[0], bars[0]

    def nearest_arm(pos: tuple[float, float], exclude: str = "") -> str:
        arms = [a for a in spec.arms if a.name != exclude]
        return min(arms, key=lambda a: math.dist(a.base, pos)).name

    bar_arm = nearest_arm(bar.position)
    return stem.name, bar.name, nearest_arm(stem.position, exclude=bar_arm), bar_arm


T_SUBTASKS = ("grab crossbar", "grab stem", "build T", "drag target")
"""Names of the four sub-tasks of the paper's Table 2, in plan order."""


def t_tool_subtasks(spec: SceneSpec) -> list[tuple[str, list[MacroStep]]]:
    """The T plan grouped by the paper's sub-tasks: the crossbar's arm grabs its near end, the
    other arm grabs the stem's near end, the stem's far end joins the crossbar's middle, the
    crossbar's arm lets go and the T drags the target home."""
    stem, bar, stem_arm, bar_arm = _t_parts(spec)
    bar_end, _ = _nearest_end(spec, bar, spec.arm(bar_arm).base)
    stem_near, stem_far = _nearest_end(spec, stem, spec.arm(stem_arm).base)
    middle = f"{bar}.{spec.tool(bar).magnets.index(0.0)}"
    return [
        (T_SUBTASKS[0], [_ordered(spec, f"{bar_arm}.hand", bar_end)]),
        (T_SUBTASKS[1], [_ordered(spec, f"{stem_arm}.hand", stem_near)]),
        (T_SUBTASKS[2], [_ordered(spec, stem_far, middle)]),
        (T_SUBTASKS[3], [MacroStep(RELEASE, bar_arm), MacroStep(GOAL)]),
    ]


def t_tool_plan(spec: SceneSpec) -> list[MacroStep]:
    """The macro-steps that build the T and drag the target home (see `t_tool_subtasks`)."""
    return [step for _, steps in t_tool_subtasks(spec) for step in steps]


def single_stick_plan(spec: SceneSpec, tool: str) -> list[tuple[str, list[MacroStep]]]:
    """The baseline without construction: the arm nearest `tool` grabs its near end and rakes."""
    pos = spec.tool(tool).position
    arm = min(spec.arms, key=lambda a: math.dist(a.base, pos)).name
    near, _ = _nearest_end(spec, tool, spec.arm(arm).base)
    return [(f"grab {tool}", [_ordered(spec, f"{arm}.hand", near)]), ("drag target", [MacroStep(GOAL)])]


@dataclass
class PlanResult:
    """Outcome of running a grouped plan once."""

    success: bool
    steps: list[int]
    """Control steps per group (sub-task), up to the one that failed."""
    failed: str | None = None
    """Label of the macro-step that failed."""


def run_plan(
    world: World, groups: list[tuple[str, list[MacroStep]]], max_steps: int = 300, oracle: Oracle | None = None
) -> PlanResult:
    """Run each group's macro-steps in order from the current world state."""
    oracle = oracle or Oracle(world)
    counts: list[int] = []
    for _, steps in groups:
        total = 0
        for step in steps:
            ok, n = run_macro_step(world, step, max_steps, oracle)
            total += n
            if not ok:
                counts.append(total)
                return PlanResult(False, counts, step.label)
        counts.append(total)
    return PlanResult(True, counts)
