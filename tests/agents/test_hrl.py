"""The hierarchical loop: a worker really learns a reaching sub-task; the manager loop runs,
checkpoints round-trip with weights_only, and flatland-train writes a resumable run directory."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from flatland_tools import runs
from flatland_tools.agents.hierarchy.checkpoint import load_trainer, trainer_state_dict
from flatland_tools.agents.hierarchy.trainer import (
    HRLTrainer,
    StateKeyPolicy,
    Worker,
    make_subtask_env,
    make_worker_net,
    profile_config,
    run_worker,
)
from flatland_tools.agents.manager.masks import count_fruitless, is_fruitless
from flatland_tools.agents.ppo.train import PPOConfig, evaluate_policy, make_vec_env, train_ppo
from flatland_tools.macro_steps import resolve_macro_step


def test_worker_learns_to_reach_the_crossbar() -> None:
    """PPO on `right.hand -> crossbar.1` (state input): success rises far above the random policy's."""
    torch.manual_seed(0)
    cfg = profile_config("smoke", inputs="state", worker_max_steps=100)
    probe = make_subtask_env(cfg, "right.hand -> crossbar.1", None)
    macro = probe.unwrapped.macro_step
    policy = StateKeyPolicy(make_worker_net(cfg, probe))

    def success() -> float:
        return float(np.mean(evaluate_policy(probe, policy, episodes=10, seed=100)["success"]))

    before = success()
    envs = make_vec_env(lambda: make_subtask_env(cfg, macro, None), 8)
    ppo = PPOConfig(num_envs=8, num_steps=64, minibatch_size=256, anneal_lr=False, learning_rate=1e-3, seed=0)
    train_ppo(envs, policy, ppo, 12_288)
    after = success()
    assert before <= 0.2
    assert after >= 0.7, (before, after)


def test_trainer_checkpoint_round_trip(tmp_path: Path) -> None:
    cfg = profile_config("smoke", inputs="state", iterations=3)
    trainer = HRLTrainer(cfg)
    trainer.train(3)
    chained = run_worker(cfg, None, trainer.macro_steps[0], None, seed=0)[0][2]
    trainer.plan_pools = {(trainer.macro_steps[0].label,): [chained]}
    trainer.plan_tallies = {(trainer.macro_steps[0].label, "target -> goal"): [0.0, 0.4]}
    trainer.plan_nodes = {(trainer.macro_steps[0].label,): (1, *trainer.root[1:])}
    runs.save_checkpoint(tmp_path, trainer_state_dict(trainer))
    restored = load_trainer(runs.load_checkpoint(tmp_path))
    assert restored.iteration == 3 and restored.env_steps == trainer.env_steps
    assert set(restored.workers) == set(trainer.workers)
    assert restored.edges == trainer.edges
    assert {n: [s.history for s in p] for n, p in restored.pools.items()} == {
        n: [s.history for s in p] for n, p in trainer.pools.items()
    }
    assert {h: [s.history for s in p] for h, p in restored.plan_pools.items()} == {
        h: [s.history for s in p] for h, p in trainer.plan_pools.items()
    }
    assert restored.plan_tallies == trainer.plan_tallies
    assert restored.plan_nodes == trainer.plan_nodes
    assert restored.fruitless == trainer.fruitless and trainer.fruitless  # every decision here counts
    obs = np.asarray(trainer.root, np.float32)
    torch.testing.assert_close(restored.manager.q_values(obs), trainer.manager.q_values(obs))
    # the two continue identically
    assert trainer.step()["macro_step"] == restored.step()["macro_step"]


@pytest.mark.parametrize(
    ("returns", "successes", "chunks"),
    [
        ([1.0, 2.0, 3.0, 4.0, 5.0], [0.0] * 5, 4),  # still rising: the whole budget
        ([1.0, 1.0, 1.0, 9.0], [0.0] * 4, 3),  # two chunks without a rise: stop
        ([1.0, 1.0, 1.0, 1.0, 1.0], [0.0, 0.03, 0.07, 0.1, 0.2], 4),  # flat return, rarely rising success
        ([1.0, 1.0, 1.0, 1.0], [0.0, 0.1, 0.1, 0.1], 4),  # success stopped rising: two more chunks
        ([1.0, 2.0, 3.0], [0.1, 0.7, 0.9], 2),  # competent: stop
    ],
)
def test_training_goes_on_while_the_worker_improves(
    returns: list[float], successes: list[float], chunks: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    trainer = HRLTrainer(profile_config("smoke", inputs="state", max_chunks=4, success_threshold=0.6))
    worker = trainer.worker(trainer.macro_steps[0])
    feed = iter(zip(returns, successes, strict=True))

    def fake_train(w: object, pool: object) -> dict:
        r, s = next(feed)
        worker.rewards.append(r)
        worker.success.append(s)
        return {}

    monkeypatch.setattr(trainer, "train_worker", fake_train)
    assert trainer.train_worker_while_improving(worker, None) == chunks
    assert len(worker.rewards) == chunks


def test_macro_step_names_resolve() -> None:
    cfg = profile_config("smoke")
    trainer = HRLTrainer(cfg)
    assert len(trainer.macro_steps) == 31
    assert resolve_macro_step(trainer.macro_steps, 0) == trainer.macro_steps[0]


def test_each_node_gets_its_own_untrained_goal_worker() -> None:
    trainer = HRLTrainer(profile_config("smoke", inputs="state", node_specific_goal_workers=True))
    goal = next(m for m in trainer.macro_steps if m.kind == "goal")
    root = trainer.root
    other = (*root[:-2], 1, 0)
    little, much = trainer.worker(goal, root), trainer.worker(goal, (*root[:-3], 1, 0, 0))
    little.steps, much.steps = 10, 1000
    with torch.no_grad():
        for p in much.net.parameters():
            p.add_(1.0)
    new = trainer.worker(goal, other)
    same = all(torch.equal(a, b) for a, b in zip(new.net.parameters(), much.net.parameters(), strict=True))
    assert not same and new.steps == 0 and len(trainer.workers) == 3


def test_the_goal_is_tried_once_at_every_node_where_it_is_allowed() -> None:
    trainer = HRLTrainer(profile_config("smoke", inputs="state", try_goal_at_new_nodes=True))
    goal = next(i for i, m in enumerate(trainer.macro_steps) if m.kind == "goal")
    root = trainer.root
    first = trainer.step()  # a real decision: the drag, trained and run from fresh layouts
    assert first["macro_step"] == "target -> goal" and (root, goal) in trainer.edges
    assert trainer._untried_goal(root) is None  # tried once: the manager decides from now on
    masked = (*root[:-2], 1, 0)
    trainer._masks[masked] = np.ones(len(trainer.macro_steps), dtype=bool)
    assert trainer._untried_goal(masked) == goal
    trainer._masks[masked][goal] = False  # not allowed there: nothing to try
    assert trainer._untried_goal(masked) is None
    assert HRLTrainer(profile_config("smoke", inputs="state"))._untried_goal(root) is None  # off by default


@pytest.mark.parametrize(
    ("count", "rate", "after"),
    [
        (0, 0.0, 1),  # a first decision in which every run failed
        (2, 0.0, 3),
        (2, 0.2, None),  # one run of five succeeded: never hidden
        (None, 0.0, None),  # it succeeded there once: failures no longer count
    ],
)
def test_fruitless_decisions_count_until_one_run_succeeds(count: int | None, rate: float, after: int | None) -> None:
    assert count_fruitless(count, rate) == after


def test_a_macro_step_that_failed_in_every_run_of_two_decisions_at_a_node_is_hidden_there() -> None:
    assert not is_fruitless(None, 2) and not is_fruitless(1, 2) and is_fruitless(2, 2)
    trainer = HRLTrainer(profile_config("smoke", inputs="state", mask_fruitless_after=2))
    root = trainer.root
    before = trainer.allowed(root).copy()
    first, second = (int(i) for i in np.flatnonzero(before)[:2])
    trainer.fruitless[(root, first)] = 2
    trainer.fruitless[(root, second)] = None  # it once worked: kept
    trainer.fruitless[((*root[:-1], 1), first)] = 5  # another node: not this one's business
    allowed = trainer.allowed(root)
    assert not allowed[first] and allowed[second] and (before | ~allowed).all() and allowed.sum() == before.sum() - 1
    for i in np.flatnonzero(before):  # never all of them: then the scene's mask
        trainer.fruitless[(root, int(i))] = 2
    assert (trainer.allowed(root) == before).all()
    off = HRLTrainer(profile_config("smoke", inputs="state"))
    off.fruitless[(root, first)] = 9
    assert off.allowed(root)[first]  # 0, the default: never hidden


def test_every_decision_updates_its_fruitless_count(monkeypatch: pytest.MonkeyPatch) -> None:
    trainer = HRLTrainer(profile_config("smoke", inputs="state", mask_fruitless_after=2))
    root, k = trainer.root, trainer.config.k_start_states
    action = int(np.flatnonzero(trainer.allowed(root))[0])
    wins = iter([0, 0, 1])

    def scripted(w: object, pool: object, train_from: object, in_turn: bool = False) -> list[tuple]:
        n = next(wins)
        return [(i < n, 10, None, root, 0.0) for i in range(k)]

    monkeypatch.setattr(trainer, "_train_and_run", scripted)
    for expected in (1, 2, None):
        trainer.node, trainer.depth = root, 0
        trainer.step(action)
        assert trainer.fruitless[(root, action)] == expected


@pytest.mark.parametrize(
    ("retries", "wins_per_try", "trained_success", "expected_trainings"),
    [
        (2, [1, 2], 0.0, 2),  # 1 of 3, then 2 of 3 (>= 0.6): trained again once, then done
        (2, [1, 1, 1], 0.0, 3),  # partial every time: the first try plus the 2 retries
        (2, [0], 0.0, 1),  # nothing works yet: no retry (the budget goes elsewhere)
        (2, [0, 0, 0], 0.05, 3),  # no greedy success, but some in training: promising
        (2, [3], 0.05, 1),  # works: no retry
        (0, [1], 0.05, 1),  # off: the paper's one try
    ],
)
def test_a_worker_that_partly_succeeds_is_trained_again(
    monkeypatch: pytest.MonkeyPatch,
    retries: int,
    wins_per_try: list[int],
    trained_success: float,
    expected_trainings: int,
) -> None:
    trainer = HRLTrainer(profile_config("smoke", inputs="state", promising_retries=retries))
    worker = trainer.worker(trainer.macro_steps[0], trainer.root)
    k = trainer.config.k_start_states
    trainings: list[Worker] = []
    tries = iter(wins_per_try)
    monkeypatch.setattr(trainer, "train_worker_while_improving", lambda w, pool: trainings.append(w) or 1)

    def scripted_runs(w: Worker, macro: object, pool: object, in_turn: bool = False) -> list[tuple]:
        wins = next(tries)
        return [(i < wins, 10, None, trainer.root, 0.0) for i in range(k)]

    worker.success.append(trained_success)  # the last training chunk's success rate
    monkeypatch.setattr(trainer, "_run", scripted_runs)
    runs = trainer._train_and_run(worker, None, None)
    assert len(trainings) == expected_trainings and all(w is worker for w in trainings)
    assert sum(r[0] for r in runs) == wins_per_try[expected_trainings - 1]  # the last runs are kept


def test_end_states_remember_the_macro_steps_that_led_there() -> None:
    cfg = profile_config("smoke", inputs="state")
    trainer = HRLTrainer(cfg)
    first, second = trainer.macro_steps[0], trainer.macro_steps[1]
    runs = run_worker(cfg, None, first, None, seed=0)  # from fresh layouts: an empty history
    assert all(r[2].history == (first.label,) for r in runs)
    again = run_worker(cfg, None, second, [r[2] for r in runs], seed=1)
    assert all(r[2].history == (first.label, second.label) for r in again)


def test_run_in_turn_starts_from_each_given_state_once_before_any_twice() -> None:
    cfg = profile_config("smoke", inputs="state", k_start_states=5)
    release = next(m for m in HRLTrainer(cfg).macro_steps if m.kind == "release")
    fresh = run_worker(cfg, None, release, None, seed=0)[0][2]
    pool = [dataclasses.replace(fresh, history=(name,)) for name in "abc"]
    runs = run_worker(cfg, None, release, pool, seed=0, in_turn=True)
    assert [r[2].history[0] for r in runs] == ["a", "b", "c", "a", "b"]
    drawn = run_worker(cfg, None, release, pool, seed=0)  # k draws with replacement: some may repeat
    assert {r[2].history[0] for r in drawn} <= set("abc")


def test_overlapped_worker_training_trains_the_worker_and_continues_its_optimizer() -> None:
    trainer = HRLTrainer(profile_config("smoke", inputs="state", overlap_worker_rollouts=True))
    macro = next(m for m in trainer.macro_steps if m.kind == "pair")
    worker = trainer.worker(macro, trainer.root)
    before = [p.detach().clone() for p in worker.net.parameters()]
    for _ in range(2):
        stats = trainer.train_worker(worker, None)
    steps = trainer.config.worker_steps
    assert stats["global_step"] == steps and worker.steps == 2 * steps == trainer.env_steps
    assert len(worker.rewards) == 2
    assert any(not torch.equal(a, b) for a, b in zip(before, worker.net.parameters(), strict=True))
    ppo = trainer.config.ppo
    updates_per_chunk = (
        steps
        // (ppo.num_envs * ppo.num_steps)
        * ppo.update_epochs
        * (ppo.num_envs * ppo.num_steps // ppo.minibatch_size)
    )
    adam_steps = {float(s["step"]) for s in worker.optimizer.state.values()}
    assert adam_steps == {2.0 * updates_per_chunk}  # the worker's own optimizer, continued
