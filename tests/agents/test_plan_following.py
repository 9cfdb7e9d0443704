"""Following a hierarchical run's plan (`agents/hierarchy/plan_following.py`): which way home to follow, chained polish
along it from fresh layouts, practice, comparing ways home and searching for new ones."""

from __future__ import annotations

import dataclasses

import pytest

from flatland_tools.agents.hierarchy.trainer import HRLTrainer, Worker, profile_config, run_worker
from flatland_tools.agents.manager.planning import loop_cuts


def test_without_a_way_home_there_is_no_plan_and_greedy_plans_follow_the_manager() -> None:
    trainer = HRLTrainer(profile_config("smoke", inputs="state"))
    assert trainer.planned_sequence() is None
    assert trainer.sequence() == trainer.greedy_sequence()
    greedy = HRLTrainer(profile_config("smoke", inputs="state", plan="greedy"))
    assert greedy.planned_sequence() == greedy.greedy_sequence() == greedy.sequence()


def test_the_plan_replays_the_way_home_that_worked_best(monkeypatch: pytest.MonkeyPatch) -> None:
    trainer = HRLTrainer(profile_config("smoke", inputs="state"))
    steps, root = trainer.macro_steps, trainer.root
    goal_index = next(i for i, m in enumerate(steps) if m.kind == "goal")
    drag = steps[goal_index].label
    a, goal_node = (1 - root[0], *root[1:]), (1 - root[0], *root[1:-1], 1)
    trainer.reached = {(root, 0): (a, 1.0), (a, goal_index): (goal_node, 1.0)}  # the shortest way
    start = run_worker(trainer.config, None, steps[0], None, seed=0)[0][2]
    longer, shorter = (steps[1].label, steps[2].label, steps[0].label), (steps[3].label, steps[0].label)
    outcomes = [(shorter, True), (longer, True), (longer, True)]  # (start state's history, drag worked)

    def goal_runs(worker: object, pool: object, *_: object) -> list[tuple]:
        return [
            (won, 10, dataclasses.replace(start, history=(*h, drag)), goal_node if won else a, 1.0)
            for h, won in outcomes
        ]

    monkeypatch.setattr(trainer, "_train_and_run", goal_runs)
    assert trainer.goal_history is None
    trainer.node = a
    assert trainer.step(action=goal_index)["goal"]
    assert trainer.goal_paths == {shorter: [1, 1], longer: [2, 2]}
    assert trainer.goal_history == (*longer, drag)  # 3/4 beats 2/3 (smoothed)
    assert [m.label for m in trainer.planned_sequence()] == [*longer, drag]  # not the shortest transitions
    outcomes = [(longer, False), (longer, False), (shorter, True)]  # the longer way stops working
    trainer.node = a
    trainer.step(action=goal_index)
    assert trainer.goal_paths == {shorter: [2, 2], longer: [2, 4]}
    assert trainer.goal_history == (*shorter, drag)


def test_polish_follows_a_plan_longer_than_a_manager_episode(monkeypatch: pytest.MonkeyPatch) -> None:
    trainer = HRLTrainer(profile_config("smoke", inputs="state", max_depth=2))
    root = trainer.root
    plan = [m for m in trainer.macro_steps if m.kind == "pair"][:3]
    plan.append(next(m for m in trainer.macro_steps if m.kind == "goal"))
    trainer.goal_paths = {tuple(m.label for m in plan[:-1]): [1, 1]}  # 4 macro-steps, more than max_depth
    assert trainer.planned_sequence() == plan
    nodes = [root, (1 - root[0], *root[1:]), (1 - root[0], 1 - root[1], *root[2:])]
    nodes.append((*nodes[2][:2], 1 - root[2], *root[3:]))
    nodes.append((*nodes[3][:-1], 1))
    start = run_worker(trainer.config, None, plan[0], None, seed=0)[0][2]

    def each_step_works(worker: Worker, pool: object, *_: object) -> list[tuple]:
        reached = nodes[plan.index(worker.macro) + 1]
        return [(True, 10, start, reached, 1.0)] * trainer.config.k_start_states

    monkeypatch.setattr(trainer, "_train_and_run", each_step_works)
    monkeypatch.setattr(trainer, "_already_done", lambda macro, pool: False)
    visited: list[str] = []
    trainer.polish(1, callback=lambda metrics: visited.append(metrics["node"]))
    assert visited == ["".join(map(str, n)) for n in nodes[:4]]  # no restart after 2 decisions


def test_chained_polish_starts_each_macro_step_where_the_last_one_ended(monkeypatch: pytest.MonkeyPatch) -> None:
    trainer = HRLTrainer(profile_config("smoke", inputs="state"))
    root = trainer.root
    plan = [m for m in trainer.macro_steps if m.kind == "pair"][:2]
    plan.append(next(m for m in trainer.macro_steps if m.kind == "goal"))
    trainer.goal_paths = {tuple(m.label for m in plan[:-1]): [1, 1]}
    nodes = [root, (1 - root[0], *root[1:]), (1 - root[0], 1 - root[1], *root[2:])]
    nodes.append((*nodes[2][:-1], 1))
    fresh = run_worker(trainer.config, None, plan[0], None, seed=0)[0][2]
    saved = dataclasses.replace(fresh, history=("saved",))
    trainer.pools = {nodes[1]: [saved], nodes[2]: [saved]}
    starts_seen: list[list | None] = []

    def each_step_works(worker: Worker, pool: list | None, *_: object) -> list[tuple]:
        starts_seen.append(pool)
        i = plan.index(worker.macro)
        end = dataclasses.replace(fresh, history=(f"end of step {i}",))
        return [(True, 10, end, nodes[i + 1], 1.0)] * trainer.config.k_start_states

    monkeypatch.setattr(trainer, "_train_and_run", each_step_works)
    monkeypatch.setattr(trainer, "_already_done", lambda macro, pool: False)
    trainer.polish(1)
    assert starts_seen[0] is None  # the root: fresh layouts
    # this round's own end states, not the node's saved ones
    assert [{s.history for s in p} for p in starts_seen[1:]] == [{("end of step 0",)}, {("end of step 1",)}]


def test_chained_polish_trains_from_the_states_gathered_at_its_place_in_the_plan(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    trainer = HRLTrainer(profile_config("smoke", inputs="state"))
    root = trainer.root
    plan = [m for m in trainer.macro_steps if m.kind == "pair"][:2]
    plan.append(next(m for m in trainer.macro_steps if m.kind == "goal"))
    labels = [m.label for m in plan]
    trainer.goal_paths = {tuple(labels[:-1]): [1, 1]}
    nodes = [root, (1 - root[0], *root[1:]), (1 - root[0], 1 - root[1], *root[2:])]
    nodes.append((*nodes[2][:-1], 1))
    fresh = run_worker(trainer.config, None, plan[0], None, seed=0)[0][2]
    trainer.pools = {nodes[1]: [fresh], nodes[2]: [fresh]}  # drifted node pools: never trained from
    calls: list[tuple[list | None, list | None, bool]] = []
    rounds = iter(range(100))
    current = {"round": 0}

    def fails_at_the_drag(worker: Worker, pool: list | None, train_from: list | None, in_turn: bool) -> list[tuple]:
        calls.append((pool, train_from, in_turn))
        i = plan.index(worker.macro)
        if i == 0:
            current["round"] = next(rounds)
        end = dataclasses.replace(fresh, history=(f"round {current['round']}", *labels[: i + 1]))
        won = i < 2  # the drag fails: every round stops there
        return [(won, 10, end, nodes[i + 1] if won else nodes[i], 0.5)] * trainer.config.k_start_states

    monkeypatch.setattr(trainer, "_train_and_run", fails_at_the_drag)
    monkeypatch.setattr(trainer, "_already_done", lambda macro, pool: False)
    trainer.polish(2)
    assert [c[2] for c in calls] == [False, True, True] * 2  # fresh layouts, then in turn
    assert calls[0][1] is None  # the root trains from fresh layouts
    k = trainer.config.k_start_states
    drag_second_round = calls[5][1]
    assert [s.history[0] for s in drag_second_round] == ["round 0"] * k + ["round 1"] * k
    assert [s.history[0] for s in calls[5][0]] == ["round 1"] * k  # run from this round's only
    assert set(trainer.plan_pools) == {tuple(labels[:1]), tuple(labels[:2])}


def test_comparing_ways_home_tries_an_untried_way_first_and_follows_the_best_measured_one() -> None:
    trainer = HRLTrainer(profile_config("smoke", inputs="state"))
    pairs = [m.label for m in trainer.macro_steps if m.kind == "pair"]
    drag = next(m.label for m in trainer.macro_steps if m.kind == "goal")
    first, second = (pairs[0],), (pairs[1], pairs[2])
    trainer.goal_paths = {first: [5, 6], second: [1, 9], (pairs[3],): [0, 4]}
    labels = lambda plan: tuple(m.label for m in plan)  # noqa: E731
    assert labels(trainer.planned_sequence()) == (*first, drag)  # nothing chained yet: the drag's tally
    assert trainer.ways_home() == [(*first, drag), (*second, drag)]  # never-won histories are no way home
    trainer.plan_tallies = {(*first, drag): [0.0, 0.0, 0.0]}
    assert labels(trainer.planned_sequence(explore=True)) == (*second, drag)  # untried: 1/2 > 1/11
    assert labels(trainer.planned_sequence()) == (*first, drag)  # evaluation: only measured ways count
    trainer.plan_tallies[(*second, drag)] = [0.4]
    assert labels(trainer.planned_sequence()) == (*second, drag)
    # only the latest rounds count: a way that began badly and now works wins
    trainer.plan_tallies[(*first, drag)] = [0.0] * 10 + [1.0] * 6
    assert labels(trainer.planned_sequence()) == (*first, drag)
    assert trainer.candidate_ways(1) == [(*first, drag)]
    assert trainer.candidate_ways(5) == [(*first, drag), (*second, drag)]
    trainer.chosen_plan = (*second, drag)  # what validation measured best is what runs
    assert labels(trainer.planned_sequence()) == (*second, drag)
    assert labels(trainer.planned_sequence(explore=True)) == (*first, drag)  # polish still explores


def test_chained_polish_tallies_each_round_and_searches_after_a_failing_one(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = profile_config("smoke", inputs="state", search_decisions=2)
    trainer = HRLTrainer(cfg)
    root, k = trainer.root, cfg.k_start_states
    plan = [m for m in trainer.macro_steps if m.kind == "pair"][:2]
    plan.append(next(m for m in trainer.macro_steps if m.kind == "goal"))
    trainer.goal_paths = {tuple(m.label for m in plan[:-1]): [1, 1]}
    nodes = [root, (1 - root[0], *root[1:]), (1 - root[0], 1 - root[1], *root[2:])]
    nodes.append((*nodes[2][:-1], 1))
    fresh = run_worker(cfg, None, plan[0], None, seed=0)[0][2]
    drag_wins = iter([[False] * k, [True] * (k - 1) + [False]])  # round 1 fails at the drag, round 2 not

    def scripted(worker: Worker, pool: list | None, train_from: list | None, in_turn: bool) -> list[tuple]:
        searching = not in_turn and (worker.macro != plan[0] or trainer.node != root)  # polish runs in turn
        if searching:
            return [(False, 10, fresh, trainer.node, 0.0)] * k
        i = plan.index(worker.macro)
        wins = next(drag_wins) if i == 2 else [True] * k
        return [(won, 10, fresh, nodes[i + 1] if won else nodes[i], 1.0) for won in wins]

    monkeypatch.setattr(trainer, "_train_and_run", scripted)
    monkeypatch.setattr(trainer, "_already_done", lambda macro, pool: False)
    monkeypatch.setattr(trainer, "_episode_start", lambda: nodes[1])  # the search starts where training would
    decisions: list[dict] = []
    trainer.polish(2, decisions.append)
    steps = [d["macro_step"] for d in decisions]
    assert steps[:3] == [m.label for m in plan] and steps[5:] == [m.label for m in plan]
    assert decisions[3]["node"] == "".join(map(str, nodes[1]))  # the search starts where training would
    assert trainer.plan_tallies == {tuple(m.label for m in plan): [0.0, pytest.approx((k - 1) / k)]}
    assert len(decisions) == 3 + 2 + 3  # no search after the round that brought 2 of 3 layouts home


@pytest.mark.parametrize("practice", [True, False])
def test_practice_trains_every_worker_along_the_plan(monkeypatch: pytest.MonkeyPatch, practice: bool) -> None:
    trainer = HRLTrainer(profile_config("smoke", inputs="state"))
    root, k = trainer.root, trainer.config.k_start_states
    step = next(m for m in trainer.macro_steps if m.kind == "pair")
    drag = next(m for m in trainer.macro_steps if m.kind == "goal")
    trainer.goal_paths = {(step.label,): [1, 1]}
    nodes = [root, (1 - root[0], *root[1:])]
    trainer.worker(step, root).steps = 100  # both exist, and succeed: only practice trains them
    trainer.worker(drag, nodes[1]).steps = 100
    fresh = run_worker(trainer.config, None, step, None, seed=0)[0][2]
    trained: list[str] = []

    def works(worker: Worker | None, macro: object, *_args: object, **_kwargs: object) -> list[tuple]:
        return [(True, 10, fresh, nodes[1] if macro == step else (*nodes[1][:-1], 1), 1.0)] * k

    def train_and_run(worker: Worker, *_args: object) -> list[tuple]:
        trained.append(worker.macro.label)
        return works(worker, worker.macro)

    monkeypatch.setattr(trainer, "_run", works)
    monkeypatch.setattr(trainer, "_train_and_run", train_and_run)
    monkeypatch.setattr(trainer, "_already_done", lambda macro, pool: False)
    homes = trainer.polish(1, practice=practice)
    assert homes == [1.0]
    assert trained == ([step.label, trainer.worker_key(drag, nodes[1])] if practice else [])


def test_loop_cuts_leave_out_each_loop_of_two_or_more_macro_steps() -> None:
    a, b, c = (0, 0, 0), (1, 0, 0), (1, 1, 0)
    plan = ("grasp", "release", "grasp again", "join", "drag")
    # before each macro-step: a, b, a, b, c -> loops (0, 2) and (1, 3); the drag stays
    assert loop_cuts(plan, [a, b, a, b, c]) == [("grasp again", "join", "drag"), ("grasp", "join", "drag")]
    assert loop_cuts(plan, [a, b, b, c, c]) == []  # a one-step stay is no loop; the drag is never cut
    assert loop_cuts(plan, [a, None, a, None, None]) == [("grasp again", "join", "drag")]
    assert loop_cuts(plan, [a, b, None, None, None]) == []  # where no round got, nothing is known
    assert loop_cuts(("x", "y", "x", "y", "drag"), [a, b, a, b, c]) == [("x", "y", "drag")]  # distinct


def test_a_loop_its_chained_rounds_came_back_through_is_left_out_as_an_untried_way(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    trainer = HRLTrainer(profile_config("smoke", inputs="state"))
    root = trainer.root
    plan = [m for m in trainer.macro_steps if m.kind == "pair"][:3]
    plan.append(next(m for m in trainer.macro_steps if m.kind == "goal"))
    labels = tuple(m.label for m in plan)
    trainer.goal_paths = {labels[:-1]: [1, 1]}
    away, other = (1 - root[0], *root[1:]), (root[0], 1 - root[1], *root[2:])
    reached = [away, root, other, root]  # the second macro-step leads back to the root; the drag fails
    fresh = run_worker(trainer.config, None, plan[0], None, seed=0)[0][2]

    def scripted(worker: Worker, pool: list | None, *_: object) -> list[tuple]:
        i = plan.index(worker.macro)
        return [(i < 3, 10, fresh, reached[i], 1.0)] * trainer.config.k_start_states

    monkeypatch.setattr(trainer, "_train_and_run", scripted)
    monkeypatch.setattr(trainer, "_already_done", lambda macro, pool: False)
    assert trainer.ways_home() == [labels]  # nothing chained yet: no node known along the plan
    trainer.polish(1)
    assert trainer.plan_nodes == {labels[:1]: away, labels[:2]: root, labels[:3]: other}
    assert trainer.place_nodes(labels) == [root, away, root, other]
    cut = labels[2:]
    assert trainer.ways_home() == [labels, cut]
    assert [m.label for m in trainer.planned_sequence(explore=True)] == list(cut)  # untried: 1/2 > 1/(k + 2)
    assert trainer.candidate_ways(2) == [labels, cut]  # validation: measured ways first
