"""Following a hierarchical run's plan: which sequence to run, and polishing the workers along it.

A mixin of `flatland_tools.agents.hierarchy.trainer.HRLTrainer` (it uses the trainer's config, macro-steps,
manager, transitions, goal tallies and `step`), kept apart so that the loop's module holds the
loop itself.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from flatland_tools.agents.config import HRLConfig
from flatland_tools.agents.hierarchy.workers import Worker
from flatland_tools.agents.manager.ddqn import DDQNAgent
from flatland_tools.agents.manager.planning import Node, best_history, loop_cuts
from flatland_tools.macro_steps import GOAL, MacroStep
from flatland_tools.world import WorldState

WAYS_HOME_WINDOW = 6
"""Chained polish rounds per way home that `chained_score` counts: the latest ones, since the
workers along a plan improve as it is polished."""


class PlanFollowing:
    """`planned_sequence`, `greedy_sequence`, `sequence`, `goal_history` and `polish` of a trainer."""

    # the trainer's, used here (see `HRLTrainer`)
    config: HRLConfig
    macro_steps: list[MacroStep]
    root: Node
    node: Node
    depth: int
    manager: DDQNAgent
    edges: dict[tuple[Node, int], tuple[Node, float, float]]
    reached: dict[tuple[Node, int], tuple[Node, float]]
    goal_paths: dict[tuple[str, ...], list[int]]
    plan_pools: dict[tuple[str, ...], list[WorldState]]
    plan_nodes: dict[tuple[str, ...], Node]
    plan_tallies: dict[tuple[str, ...], list[float]]
    chosen_plan: tuple[str, ...] | None
    last_ends: list[WorldState]
    workers: dict[str, Worker]
    worker_key: Callable[[MacroStep, Node | None], str]
    step: Callable[..., dict[str, Any]]
    allowed: Callable[[Node], np.ndarray]
    _episode_start: Callable[[], Node]

    @property
    def goal_history(self) -> tuple[str, ...] | None:
        """The macro-steps (labels) of the way home that worked best (`best_history` of
        `goal_paths`), plus the drag; None before any goal. A history can hold loops (a grasp and
        its release) picked up on the way to a restart node."""
        best = best_history(self.goal_paths)
        drag = next(m for m in self.macro_steps if m.kind == GOAL)
        return None if best is None else (*best, drag.label)

    def ways_home(self) -> list[tuple[str, ...]]:
        """The plans (macro-step labels, ending with the drag) of every way home found so far: each
        start-state history after which the drag worked at least once, and each plan already run
        chained (`plan_tallies`), in the order found; then each of these with a loop left out where
        its chained rounds came back to an abstract state (`loop_cuts` of `plan_nodes`), as untried
        ways (a history picked up on the way to a restart node can hold a grasp and its release)."""
        drag = next(m for m in self.macro_steps if m.kind == GOAL)
        found = [(*h, drag.label) for h, (wins, _) in self.goal_paths.items() if wins > 0]
        ways = list(dict.fromkeys([*found, *self.plan_tallies]))
        cuts = [cut for plan in ways for cut in loop_cuts(plan, self.place_nodes(plan))]
        return list(dict.fromkeys([*ways, *cuts]))

    def place_nodes(self, plan: tuple[str, ...]) -> list[Node | None]:
        """The abstract state before each macro-step of `plan` in its latest chained polish round
        that got there (`plan_nodes`; the root first), None where no round got there."""
        return [self.root, *(self.plan_nodes.get(plan[:index]) for index in range(1, len(plan)))]

    def chained_score(self, plan: tuple[str, ...], optimistic: bool) -> float:
        """How often `plan` brought the target home over its latest `WAYS_HOME_WINDOW` chained
        polish rounds (the mean of their fractions); `optimistic`: smoothed as
        ``(home + 1) / (runs + 2)`` over the rounds' k runs each, so that an untried plan scores 1/2."""
        rounds = self.plan_tallies.get(plan, [])[-WAYS_HOME_WINDOW:]
        if optimistic:
            k = self.config.k_start_states
            return (sum(rounds) * k + 1) / (len(rounds) * k + 2)
        return float(np.mean(rounds)) if rounds else -1.0

    def planned_sequence(self, explore: bool = False) -> list[MacroStep] | None:
        """The sequence to follow from the root to the goal, or None if no goal was reached.

        With ``plan="greedy"``: the DDQN's greedy sequence. With ``plan="ways_home"``: a way home
        (`ways_home`): with `explore` (polish's choice of the way to run next) the best optimistic
        `chained_score`, so that untried ways get their turn; otherwise the way the latest
        validation chose (`chosen_plan`), else the best measured `chained_score`, else
        `goal_history`. Abstract states are not Markov: two paths into one node can leave the
        tools in places that suit the next macro-step differently, so a plan replays what worked
        (a history of macro-steps) rather than a path through the abstract transitions.
        """
        if self.config.plan == "greedy":
            return self.greedy_sequence()
        by_label = {m.label: m for m in self.macro_steps}
        if self.chosen_plan is not None and not explore:
            return [by_label[label] for label in self.chosen_plan]
        if self.plan_tallies:
            # ties go to the way found first (`max` keeps the first maximum)
            best = max(self.ways_home(), key=lambda plan: self.chained_score(plan, optimistic=explore))
            return [by_label[label] for label in best]
        if self.goal_history:
            return [by_label[label] for label in self.goal_history]
        return None

    def candidate_ways(self, count: int) -> list[tuple[str, ...]]:
        """Up to `count` ways home to validate: those with the best measured `chained_score` first
        (a way never run chained scores last), in the order found on ties."""
        ways = self.ways_home() if self.plan_tallies else ([self.goal_history] if self.goal_history else [])
        ranked = sorted(ways, key=lambda plan: -self.chained_score(plan, optimistic=False))
        return ranked[: max(0, count)]

    def sequence(self) -> list[MacroStep]:
        """The sequence to run: the planned one if a goal was reached, else the manager's greedy one."""
        return self.planned_sequence() or self.greedy_sequence()

    def polish(
        self, rounds: int, callback: Callable[[dict[str, Any]], None] | None = None, practice: bool = False
    ) -> list[float]:
        """Follow the plan (``planned_sequence(explore=True)``) from the root `rounds` times with
        forced decisions, chained: each macro-step runs from the end states the one before reached
        in this round (k fresh training layouts at the root), each in turn. A worker that fails
        there (or, with `practice`, every worker along the plan) trains from `plan_pools`: the
        latest `pool_size` chained states at its place in the plan, gathered over rounds from fresh
        layouts, so their variety does not drift away along the chain as pools fed from pools do.
        Each round's fraction of layouts brought home joins `plan_tallies`; after a round below
        `success_threshold`, `search_decisions` of the manager's own decisions follow. Returns the
        rounds' fractions."""
        cfg = self.config
        homes = []
        for _ in range(rounds):
            plan = self.planned_sequence(explore=True)
            if plan is None:
                break
            home = self._follow_once(plan, callback, practice)
            homes.append(home)
            self.plan_tallies.setdefault(tuple(m.label for m in plan), []).append(home)
            if home < cfg.success_threshold and cfg.search_decisions > 0:
                self._search(cfg.search_decisions, callback)
            self.node, self.depth = self.root, 0
        return homes

    def _search(self, decisions: int, callback: Callable[[dict[str, Any]], None] | None) -> None:
        """`decisions` of the manager's own decisions from an episode start."""
        self.node, self.depth = self._episode_start(), 0
        for _ in range(decisions):
            metrics = self.step()
            if callback is not None:
                callback(metrics)

    def _follow_once(
        self, plan: list[MacroStep], callback: Callable[[dict[str, Any]], None] | None, practice: bool
    ) -> float:
        """One chained polish round along `plan` from the root (see `polish`); returns the fraction
        of its layouts brought home, the product of the step success rates (0 if the plan broke off)."""
        self.node, self.depth = self.root, 0
        chain: list[WorldState] | None = None  # this round's own end states (None: fresh layouts)
        home = 1.0
        for index, macro in enumerate(plan):
            train_from = None
            if chain is not None:
                self.plan_nodes[tuple(m.label for m in plan[:index])] = self.node
                kept = self.plan_pools.setdefault(tuple(m.label for m in plan[:index]), [])
                kept.extend(s.copy() for s in chain)
                del kept[: -self.config.pool_size]
                train_from = list(kept)
            # the plan may be longer than a manager episode (a replayed history spans restarts)
            metrics = self.step(
                action=self.macro_steps.index(macro),
                practice=practice,
                max_depth=len(plan),
                starts=chain,
                train_from=train_from,
            )
            chain = list(self.last_ends)
            if callback is not None:
                callback(metrics)
            home *= metrics["worker_success"]
            if metrics["goal"]:
                return home
            if metrics["worker_success"] < self.config.success_threshold:
                break
        return 0.0

    def greedy_sequence(self) -> list[MacroStep]:
        """The manager's greedy plan from the root, following the transitions it has seen."""
        node, plan, seen = self.root, [], set()
        for _ in range(self.config.max_depth):
            q = self.manager.q_values(np.asarray(node, np.float32))
            allowed = torch.as_tensor(self.allowed(node), device=q.device)
            action = int(q.masked_fill(~allowed, float("-inf")).argmax())
            plan.append(self.macro_steps[action])
            edge = self.edges.get((node, action))
            if edge is None or edge[0] == node or (node, action) in seen:
                break
            seen.add((node, action))
            node = edge[0]
            if node[-1]:
                break
        return plan
