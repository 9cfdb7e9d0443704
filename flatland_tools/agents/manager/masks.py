"""Which macro-steps the manager may pick at an abstract state: generic rules, none names a plan.

A macro-step is offered only if its success could change the abstract state from at least one of
the node's start states (not a pair that can only touch, not a pair the magnet rule forbids
there), if it does not already hold in all of them, and (``carried_only``) if at least one of a
pair's points moves with an arm.
A macro-step whose runs at a node all failed in enough decisions there is fruitless, and hidden
(`count_fruitless`, `is_fruitless`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from flatland_tools.macro_steps import PAIR, MacroStep
from flatland_tools.world import World, WorldState


def macro_step_mask(
    world: World, macro_steps: Sequence[MacroStep], states: Sequence[WorldState], carried_only: bool = True
) -> np.ndarray:
    """Bool ``(len(macro_steps),)`` of the macro-steps allowed at a node with start `states`
    (restored one by one into `world`); all True if no macro-step passes."""
    mask = np.array(
        [
            could_change_in_any(world, m, states)
            and not holds_in_all(world, m, states)
            and (not carried_only or m.kind != PAIR or carried_in_any(world, m, states))
            for m in macro_steps
        ],
        dtype=bool,
    )
    return mask if mask.any() else np.ones(len(macro_steps), dtype=bool)


def could_change_in_any(world: World, macro: MacroStep, states: Sequence[WorldState]) -> bool:
    """Whether `macro` could change the abstract state from at least one of `states`."""
    for state in states:
        world.set_state(state)
        if world.could_change_abstract_state(macro):
            return True
    return False


def carried_in_any(world: World, macro: MacroStep, states: Sequence[WorldState]) -> bool:
    """Whether one of the pair's points moves with an arm in at least one of `states`."""
    for state in states:
        world.set_state(state)
        if world.carried_by_arms(macro.a) or world.carried_by_arms(macro.b):
            return True
    return False


def holds_in_all(world: World, macro: MacroStep, states: Sequence[WorldState]) -> bool:
    """Whether `macro` already holds in every one of `states`."""
    for state in states:
        world.set_state(state)
        if not world.success(macro):
            return False
    return True


def count_fruitless(count: int | None, rate: float) -> int | None:
    """A (node, macro-step)'s count of fruitless decisions after one whose runs succeeded at `rate`
    (fraction): one more if none succeeded, None (for good) once one did."""
    if count is None or rate > 0.0:
        return None
    return count + 1


def is_fruitless(count: int | None, limit: int) -> bool:
    """Whether a (node, macro-step) with `count` fruitless decisions is hidden at `limit` (>= 1)."""
    return count is not None and count >= limit
