"""Distillation: the imitation loss by hand, and a pixel student that gets closer to its teacher."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from flatland_tools.agents.hierarchy.distill import (
    DistillConfig,
    _mastered,
    distill_trainer,
    distill_worker,
    imitation_loss,
    own_start_states,
)
from flatland_tools.agents.hierarchy.plan_places import sequence_nodes
from flatland_tools.agents.hierarchy.trainer import HRLTrainer, StateKeyPolicy, profile_config
from flatland_tools.agents.networks import MLPActorCritic
from flatland_tools.macro_steps import GOAL, PAIR, RELEASE, MacroStep
from flatland_tools.oracle import run_macro_step
from flatland_tools.spec import resolve_scene
from flatland_tools.world import PhysicsError, World


def test_imitation_loss_by_hand() -> None:
    mean = torch.tensor([[0.0, 1.0], [1.0, -1.0]])
    target = torch.tensor([[1.0, 1.0], [1.0, 1.0]])
    # squared errors 1, 0, 0, 4 -> mean 1.25
    assert float(imitation_loss(mean, target)) == pytest.approx(1.25)


def _varying_teacher() -> MLPActorCritic:
    """A state teacher for the smoke scene whose actions vary with the state (a fresh actor head is ~0)."""
    torch.manual_seed(0)
    n_state = 12 + 2 * 8 + 16  # proprio, 8 salient points, 16 compatible pairs
    teacher_net = MLPActorCritic(n_state, 6, hidden=32)
    with torch.no_grad():
        teacher_net.actor_mean[-1].weight.normal_(0.0, 0.5)
    return teacher_net


def test_student_loss_falls_while_imitating_a_state_teacher() -> None:
    config = profile_config("smoke", inputs="vision+proprio", worker_max_steps=40)
    trainer = HRLTrainer(config)
    macro = MacroStep("pair", "right.hand", "crossbar.0")
    student = trainer.worker(macro)
    teacher_net = _varying_teacher()
    dcfg = DistillConfig(rounds=3, steps_per_round=256, num_envs=2, epochs=4, minibatch_size=64, beta=1.0)
    history = distill_worker(config, macro, None, StateKeyPolicy(teacher_net), student, dcfg)
    assert history["env_steps"] == 3 * 256
    assert history["loss"][-1] < 0.5 * history["loss"][0]
    assert "final_loss" not in history


def test_the_distilled_steps_go_on_past_a_release_that_leaves_the_abstract_state_as_it_was() -> None:
    trainer = HRLTrainer(profile_config("smoke", inputs="state"))
    steps = trainer.macro_steps
    grasp, other = [m for m in steps if m.kind == PAIR and m.a.endswith(".hand")][:2]
    release = next(m for m in steps if m.kind == RELEASE)
    drag = next(m for m in steps if m.kind == GOAL)
    after = (1, *trainer.root[1:])  # the abstract state the grasp led to
    trainer.reached[(trainer.root, steps.index(grasp))] = (after, 1.0)
    trainer.chosen_plan = (grasp.label, release.label, drag.label)  # the release moves nothing
    assert sequence_nodes(trainer) == [(grasp, trainer.root), (release, after), (drag, after)]
    trainer.chosen_plan = (grasp.label, other.label, drag.label)  # a pair never seen to move ends it
    assert sequence_nodes(trainer) == [(grasp, trainer.root), (other, after)]


def test_each_place_in_the_plan_starts_where_most_of_its_chained_polish_states_are() -> None:
    trainer = HRLTrainer(profile_config("smoke", inputs="state"))
    steps = trainer.macro_steps
    grasp = next(m for m in steps if m.label == "left.hand -> stem.1")
    drag = next(m for m in steps if m.kind == GOAL)
    world = World(resolve_scene(trainer.config.scene))
    world.reset(np.random.default_rng(0))
    fresh = world.get_state()
    assert run_macro_step(world, grasp)[0]
    held, holding = world.get_state(), world.abstract_state()
    world.close()
    assert holding != trainer.root
    elsewhere = (*trainer.root[:-2], 1, 0)  # where the grasp led once, on another path
    trainer.reached[(trainer.root, steps.index(grasp))] = (elsewhere, 1.0)
    trainer.chosen_plan = (grasp.label, drag.label)
    trainer.plan_pools[(grasp.label,)] = [held, fresh, held]  # two of three hold the stick
    assert sequence_nodes(trainer) == [(grasp, trainer.root), (drag, holding)]
    trainer.reached.clear()  # the chained states alone carry the walk on
    assert sequence_nodes(trainer) == [(grasp, trainer.root), (drag, holding)]
    trainer.plan_pools[(grasp.label,)] = [fresh, held]  # a tie: the first state's
    assert sequence_nodes(trainer) == [(grasp, trainer.root), (drag, trainer.root)]


def test_the_first_round_never_counts_towards_mastery() -> None:
    assert not _mastered([1.0, 1.0], stop_success=0.95)  # only one round after the first
    assert _mastered([1.0, 0.96, 0.97], stop_success=0.95)
    assert not _mastered([1.0, 0.96, 0.90], stop_success=0.95)
    assert not _mastered([0.2, 0.97, 0.96, 0.50], stop_success=0.95)  # the last two must both reach it


def test_a_continued_student_trains_two_rounds_after_the_first_before_it_stops() -> None:
    # beta 0 (a student that goes on from an earlier stage acts from the first round); every round
    # that ends an episode reaches a stop fraction of 0, so the rounds end after the third
    config = profile_config("smoke", inputs="vision+proprio", worker_max_steps=10)
    macro = MacroStep("pair", "right.hand", "crossbar.0")
    student = HRLTrainer(config).worker(macro)
    dcfg = DistillConfig(
        rounds=5, steps_per_round=64, num_envs=2, epochs=1, minibatch_size=32, beta=0.0, stop_success=0.0
    )
    history = distill_worker(config, macro, None, StateKeyPolicy(_varying_teacher()), student, dcfg)
    assert len(history["success"]) == 3
    assert history["env_steps"] == 3 * 64


def test_final_epochs_fit_the_aggregated_data_further_with_a_falling_learning_rate(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    config = profile_config("smoke", inputs="vision+proprio", worker_max_steps=40)
    macro = MacroStep("pair", "right.hand", "crossbar.0")
    teacher_net = _varying_teacher()
    dcfg = DistillConfig(rounds=2, steps_per_round=256, num_envs=2, epochs=2, minibatch_size=64, final_epochs=4)
    student = HRLTrainer(config).worker(macro)
    lrs = []
    real_step = torch.optim.Adam.step

    def recording_step(self: torch.optim.Adam, *args, **kwargs):
        lrs.append(self.param_groups[0]["lr"])
        return real_step(self, *args, **kwargs)

    monkeypatch.setattr(torch.optim.Adam, "step", recording_step)
    history = distill_worker(config, macro, None, StateKeyPolicy(teacher_net), student, dcfg)
    assert history["env_steps"] == 2 * 256  # the final passes label nothing new
    assert len(history["final_loss"]) == 4
    assert history["final_loss"][-1] < history["loss"][-1]
    per_pass = 512 // 64  # minibatches per pass over the 512 labelled samples
    final_lrs = lrs[-4 * per_pass :]
    assert [final_lrs[i * per_pass] for i in range(4)] == pytest.approx([3e-4, 2.25e-4, 1.5e-4, 0.75e-4])


def test_distill_needs_a_state_teacher() -> None:
    trainer = HRLTrainer(profile_config("smoke", inputs="vision"))
    with pytest.raises(ValueError, match="inputs='state'"):
        distill_trainer(trainer, "vision+proprio")
    assert np.isfinite(trainer.env_steps)


def test_distill_goes_on_from_earlier_students() -> None:
    teacher = HRLTrainer(profile_config("smoke", inputs="state", worker_max_steps=20))
    macro = MacroStep("pair", "right.hand", "crossbar.0")
    key = teacher.worker_key(macro, teacher.root)
    teacher.worker(macro, teacher.root)
    teacher.sequence = lambda: [macro]  # type: ignore[method-assign]
    small = DistillConfig(rounds=1, steps_per_round=32, num_envs=2, minibatch_size=16, seed=3)
    first, _ = distill_trainer(teacher, "vision", small, log=lambda *_: None)
    frozen = DistillConfig(**{**small.to_dict(), "learning_rate": 0.0})  # no update: the weights show the start
    second, report = distill_trainer(teacher, "vision", frozen, log=lambda *_: None, students=first)
    assert report["continued"] == [key]
    for a, b in zip(first.workers[key].net.parameters(), second.workers[key].net.parameters(), strict=True):
        assert torch.equal(a, b)
    assert second.workers[key].steps == 2 * 32 and len(second.workers[key].success) == 2
    fresh, report = distill_trainer(teacher, "vision", frozen, log=lambda *_: None)
    assert report["continued"] == []
    assert not all(
        torch.equal(a, b)
        for a, b in zip(first.workers[key].net.parameters(), fresh.workers[key].net.parameters(), strict=True)
    )
    with pytest.raises(ValueError, match="inputs='vision'"):
        distill_trainer(teacher, "vision+proprio", small, students=first)


def test_distilling_in_two_processes_gives_the_same_students() -> None:
    teacher = HRLTrainer(profile_config("smoke", inputs="state", worker_max_steps=20))
    first, second = MacroStep("pair", "right.hand", "crossbar.0"), MacroStep("pair", "left.hand", "stem.0")
    for macro in (first, second):
        teacher.worker(macro, teacher.root)
    after_first = (*teacher.root[:-1][:-1], 1, 0)  # some other abstract state for the second macro-step
    teacher.reached[(teacher.root, teacher.macro_steps.index(first))] = (after_first, 1.0)
    teacher.sequence = lambda: [first, second]  # type: ignore[method-assign]
    students = []
    for processes in (1, 2):
        torch.manual_seed(0)  # the same fresh student networks
        dcfg = DistillConfig(rounds=1, steps_per_round=32, num_envs=2, minibatch_size=16, seed=3, processes=processes)
        student, report = distill_trainer(teacher, "vision", dcfg, log=lambda *_: None)
        assert len(report["macro_steps"]) == 2
        students.append(student)
    for key in students[0].workers:
        for a, b in zip(
            students[0].workers[key].net.parameters(), students[1].workers[key].net.parameters(), strict=True
        ):
            assert torch.equal(a, b), key


def test_own_start_states_are_the_states_the_students_sequence_reaches() -> None:
    trainer = HRLTrainer(profile_config("smoke", inputs="vision", worker_max_steps=10))
    reach = MacroStep("pair", "right.hand", "crossbar.0")
    trainer.worker(reach, trainer.root)  # untrained: it fails, so nothing past the root is reached
    trainer.sequence = lambda: [reach, MacroStep("release", "right")]  # type: ignore[method-assign]
    states = own_start_states(trainer, episodes=3, seed=7)
    assert list(states) == [trainer.root] and len(states[trainer.root]) == 3
    again = own_start_states(trainer, episodes=3, seed=7)[trainer.root]
    assert [s.backend.poses.tolist() for s in again] == [s.backend.poses.tolist() for s in states[trainer.root]]


def test_own_start_states_end_an_episode_whose_physics_blows_up(monkeypatch: pytest.MonkeyPatch) -> None:
    """A student that throws a body (`PhysicsError`) fails its macro-step there, as in evaluation:
    the states reached before it are kept and the next episode starts as usual."""
    trainer = HRLTrainer(profile_config("smoke", inputs="vision", worker_max_steps=10))
    reach = MacroStep("pair", "right.hand", "crossbar.0")
    trainer.worker(reach, trainer.root)
    trainer.sequence = lambda: [reach, MacroStep("release", "right")]  # type: ignore[method-assign]

    def blow_up(self: World, commands: np.ndarray) -> None:
        raise PhysicsError("thrown")

    monkeypatch.setattr(World, "step", blow_up)
    states = own_start_states(trainer, episodes=3, seed=7)
    assert list(states) == [trainer.root] and len(states[trainer.root]) == 3
