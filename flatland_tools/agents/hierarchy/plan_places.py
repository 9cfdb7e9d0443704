"""Where each macro-step of a teacher's plan starts: the abstract state (node) of every place in
its sequence, and the keys of the workers the sequence runs there (the students distillation
makes, the workers a pretrained-agent file keeps)."""

from __future__ import annotations

from flatland_tools.agents.hierarchy.trainer import HRLTrainer, Node
from flatland_tools.macro_steps import RELEASE, MacroStep
from flatland_tools.spec import resolve_scene
from flatland_tools.world import World, WorldState


def sequence_worker_keys(trainer: HRLTrainer) -> list[str]:
    """The keys of the workers `trainer`'s sequence runs, at the abstract states it passes through."""
    return [trainer.worker_key(macro, node) for macro, node in sequence_nodes(trainer)]


def sequence_nodes(teacher: HRLTrainer) -> list[tuple[MacroStep, Node]]:
    """The teacher's sequence with the abstract state each macro-step starts from: the one most of
    its chained polish start states at that place in the plan are in (`plan_pools`; abstract states
    are not Markov, so where a path led once is not where the plan leads), else the one the
    macro-step before was seen to reach (`reached`). Without either, the sequence ends at the first
    macro-step never seen to move the abstract state; a release there (an empty hand's, which leaves
    the abstract state as it was) does not end it."""
    sequence = teacher.sequence()
    if not sequence:
        return []
    labels = tuple(m.label for m in sequence)
    world = World(resolve_scene(teacher.config.scene), teacher.config.backend) if teacher.plan_pools else None
    out, node = [(sequence[0], teacher.root)], teacher.root
    try:
        for index in range(1, len(sequence)):
            before = sequence[index - 1]
            chained = teacher.plan_pools.get(labels[:index])
            reached = teacher.reached.get((node, teacher.macro_steps.index(before)))
            if chained and world is not None:
                node = majority_node(world, chained)
            elif reached is not None and reached[0] != node:
                node = reached[0]
            elif before.kind != RELEASE:
                break
            out.append((sequence[index], node))
    finally:
        if world is not None:
            world.close()
    return out


def majority_node(world: World, states: list[WorldState]) -> Node:
    """The abstract state most of `states` are in (the first such on ties), read in `world`."""
    counts: dict[Node, int] = {}
    for state in states:
        world.set_state(state)
        node = world.abstract_state()
        counts[node] = counts.get(node, 0) + 1
    return max(counts, key=counts.__getitem__)
