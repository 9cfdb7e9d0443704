"""The pipeline's stages (`agents/hierarchy/pipeline.py`): when each ends, what it keeps, and that every
choice is measured on validation layouts and never on test ones."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from flatland_tools.agents.hierarchy import pipeline as pipe
from flatland_tools.agents.hierarchy.evaluate import EvalResult
from flatland_tools.agents.hierarchy.trainer import HRLTrainer, profile_config
from flatland_tools.spec.layout_ranges import RANGES, TEST, TRAINING, VALIDATION, range_of


def test_the_three_layout_ranges_are_disjoint_and_draws_stay_in_training() -> None:
    for a in RANGES:
        for b in RANGES:
            assert a is b or a.stop <= b.start or b.stop <= a.start
    rng = np.random.default_rng(0)
    for _ in range(1000):
        seed = TRAINING.draw(rng, span=8)
        assert seed in TRAINING and seed + 7 in TRAINING
    assert range_of(VALIDATION.seed(3)) is VALIDATION and range_of(TEST.seed(0)) is TEST
    with pytest.raises(ValueError, match="validation layout index"):
        VALIDATION.seed(-1)


def _trainer(**fields: Any) -> HRLTrainer:
    return HRLTrainer(pipe.hierarchy_config(profile_config("smoke", inputs="state", **fields)))


def _first_weight(trainer: HRLTrainer) -> float:
    worker = next(iter(trainer.workers.values()))
    return float(next(worker.net.parameters()).detach().flatten()[0])


def _scripted_phase(monkeypatch: pytest.MonkeyPatch, trainer: HRLTrainer, scores: list[float]) -> list[str]:
    """Polish adds 1 to a worker's first weight and 100 env steps per round; validation returns
    `scores` in turn and records which layout range it was asked for."""
    plan = ("a -> b", "target -> goal")
    asked: list[str] = []
    scores_left = iter(scores)

    def polish(rounds: int, callback: Any = None, practice: bool = False) -> list[float]:
        worker = next(iter(trainer.workers.values()))
        with torch.no_grad():
            next(worker.net.parameters()).flatten()[0] += float(rounds)
        trainer.env_steps += 100 * rounds
        trainer.iteration += rounds  # one decision per round here
        return [0.0] * rounds

    def validate(t: HRLTrainer, episodes: int, ways: int) -> tuple[float, tuple[str, ...]]:
        asked.append("validation")
        return next(scores_left), plan

    monkeypatch.setattr(trainer, "polish", polish)
    monkeypatch.setattr(trainer, "planned_sequence", lambda explore=False: ["something"])
    monkeypatch.setattr(pipe, "validate", validate)
    return asked


def _phase(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, stage: str, fields: dict, scores: list[float], polish_best=None
) -> tuple[pipe.Pipeline, HRLTrainer, list[str], float]:
    """A pipeline at `stage` (polish or practice) over a trainer with one worker, scripted by
    `_scripted_phase`; returns (pipeline, trainer, validations asked, the worker's first weight)."""
    config = profile_config("smoke", inputs="state", pipeline=fields)
    trainer = HRLTrainer(config)
    trainer.worker(trainer.macro_steps[0], trainer.root)
    start = _first_weight(trainer)
    asked = _scripted_phase(monkeypatch, trainer, scores)
    run = pipe.Pipeline(tmp_path, config, record=lambda m: None, log=lambda s: None)
    run.stage_log.stage = stage
    if polish_best is not None:
        run.stage_log.finished["polish"] = {"validation": polish_best}
    return run, trainer, asked, start


def test_a_phase_keeps_the_best_validated_state_and_undoes_the_rest(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fields = {"polish_rounds": 6, "validate_every": 2}
    run, trainer, asked, start = _phase(tmp_path, monkeypatch, "polish", fields, [0.2, 0.6, 0.4, 0.5])
    kept = run._polish(trainer)
    assert asked == ["validation"] * 4  # the start, then after each block of 2 rounds
    assert _first_weight(kept) == pytest.approx(start + 2.0)  # the state validated at 0.6
    assert kept.env_steps == trainer.env_steps == 600  # the undone rounds' steps still count
    assert kept.iteration == 6  # and their decisions (metrics.csv's rows stay numbered in order)
    summary = pipe.StageLog.read(tmp_path).finished["polish"]
    assert summary["validation"] == 0.6 and summary["kept_round"] == 2 and summary["rounds"] == 6
    assert summary["validations"] == [[0, 0.2], [2, 0.6], [4, 0.4], [6, 0.5]]
    assert pipe.StageLog.read(tmp_path).stage == "practice"


def test_a_phase_ends_early_at_the_target_and_practice_starts_from_polish_best(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fields = {"practice_rounds": 8, "validate_every": 2}
    run, trainer, asked, _ = _phase(tmp_path, monkeypatch, "practice", fields, [0.5, 0.97], polish_best=0.3)
    run._practice(trainer)
    summary = pipe.StageLog.read(tmp_path).finished["practice"]
    assert len(asked) == 2  # no validation of the start: polish's best is where practice starts
    assert summary["validations"] == [[0, 0.3], [2, 0.5], [4, 0.97]] and summary["rounds"] == 4


def test_a_phase_stops_at_the_budget_after_the_round_that_reaches_it_and_validates_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fields = {"polish_rounds": 40, "validate_every": 3, "budget_steps": 450}
    run, trainer, asked, _ = _phase(tmp_path, monkeypatch, "polish", fields, [0.1, 0.2, 0.3])
    run._polish(trainer)
    summary = pipe.StageLog.read(tmp_path).finished["polish"]
    assert summary["rounds"] == 5 and trainer.env_steps == 500  # at most one round past the budget
    assert summary["validations"] == [[0, 0.1], [3, 0.2], [5, 0.3]] and len(asked) == 3


def test_the_budget_ends_practice_only_after_its_minimum_rounds(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fields = {"practice_rounds": 10, "validate_every": 3, "budget_steps": 50, "practice_min_rounds": 4}
    run, trainer, asked, _ = _phase(tmp_path, monkeypatch, "practice", fields, [0.4, 0.6], polish_best=0.3)
    trainer.env_steps = 100  # discovery and polish spent the budget
    run._practice(trainer)
    summary = pipe.StageLog.read(tmp_path).finished["practice"]
    assert summary["rounds"] == 4 and trainer.env_steps == 500  # 4 rounds past the budget
    assert summary["validations"] == [[0, 0.3], [3, 0.4], [4, 0.6]] and len(asked) == 2
    assert summary["validation"] == 0.6 and summary["kept_round"] == 4
    # polish keeps the plain budget: it runs no round once the budget is spent
    run, trainer, asked, _ = _phase(tmp_path / "polish", monkeypatch, "polish", fields, [0.2])
    trainer.env_steps = 100
    run._polish(trainer)
    assert pipe.StageLog.read(tmp_path / "polish").finished["polish"]["rounds"] == 0


def test_an_interrupted_phase_resumes_at_the_round_it_stopped_in(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fields = {"polish_rounds": 4, "validate_every": 2}
    run, trainer, _, start = _phase(tmp_path, monkeypatch, "polish", fields, [0.2, 0.5, 0.4])
    scripted, calls = trainer.polish, []

    def polish_then_stop(rounds: int, callback: Any = None, practice: bool = False) -> list[float]:
        calls.append(rounds)
        if len(calls) == 4:  # Ctrl-C in the second block's second round
            raise KeyboardInterrupt
        return scripted(rounds, callback, practice)

    monkeypatch.setattr(trainer, "polish", polish_then_stop)
    with pytest.raises(KeyboardInterrupt):
        run._polish(trainer)
    log = pipe.StageLog.read(tmp_path)
    assert log.stage == "polish" and log.phase["rounds"] == 3 and log.phase["validations"] == [[0, 0.2], [2, 0.5]]
    resumed = pipe.Pipeline(tmp_path, run.config, record=lambda m: None, log=lambda s: None)
    again = resumed.load()
    assert _first_weight(again) == pytest.approx(start + 3.0)  # three rounds done, none lost
    _scripted_phase(monkeypatch, again, [0.4])
    kept = resumed._polish(again)
    summary = pipe.StageLog.read(tmp_path).finished["polish"]
    assert summary["rounds"] == 4 and summary["validations"] == [[0, 0.2], [2, 0.5], [4, 0.4]]
    assert _first_weight(kept) == pytest.approx(start + 2.0) and summary["kept_round"] == 2


def test_practice_that_validates_worse_is_undone(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fields = {"practice_rounds": 4, "validate_every": 2}
    run, trainer, _, start = _phase(tmp_path, monkeypatch, "practice", fields, [0.7, 0.7], polish_best=0.8)
    kept = run._practice(trainer)  # a tie is no improvement either
    assert _first_weight(kept) == pytest.approx(start)
    assert pipe.StageLog.read(tmp_path).finished["practice"]["kept_round"] == 0


def test_a_polish_still_below_restart_below_at_restart_round_starts_over_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fields = {"polish_rounds": 8, "validate_every": 2, "restart_round": 4, "restart_below": 0.25}
    run, trainer, asked, start = _phase(tmp_path, monkeypatch, "polish", fields, [0.0, 0.2, 0.1])
    fresh = run._polish(trainer)
    assert len(asked) == 3  # the start, rounds 2 and 4: the restart comes at round 4's validation
    assert fresh is not trainer and fresh.config.seed == trainer.config.seed + pipe.RESTART_SEED_OFFSET
    assert not fresh.workers and fresh.env_steps == 400  # the run's counts go on
    assert fresh.iteration == trainer.iteration
    log = pipe.StageLog.read(tmp_path)
    assert log.stage == "discover" and log.finished == {} and log.phase == {}
    assert log.attempts == [
        {
            "seed": trainer.config.seed,
            "validation": 0.2,
            "env_steps": 400,
            "decisions": trainer.iteration,
            "polish_validations": [[0, 0.0], [2, 0.2], [4, 0.1]],
            "finished": {},
        }
    ]
    first = run.load(pipe.FIRST_ATTEMPT)  # the first attempt's best state: after round 2
    assert _first_weight(first) == pytest.approx(start + 2.0)
    assert run.load().config.seed == fresh.config.seed  # --resume goes on with the new hierarchy


def test_a_polish_at_restart_below_or_a_second_attempt_does_not_start_over(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fields = {"polish_rounds": 4, "validate_every": 2, "restart_round": 2, "restart_below": 0.25}
    run, trainer, _, _ = _phase(tmp_path / "a", monkeypatch, "polish", fields, [0.0, 0.25, 0.0])
    assert run._polish(trainer) is not None and pipe.StageLog.read(tmp_path / "a").stage == "practice"
    run, trainer, _, _ = _phase(tmp_path / "b", monkeypatch, "polish", fields, [0.0, 0.1, 0.1])
    run.stage_log.attempts.append({"seed": 0, "validation": 0.0})
    run._polish(trainer)
    log = pipe.StageLog.read(tmp_path / "b")
    assert log.stage == "practice" and len(log.attempts) == 1


@pytest.mark.parametrize(("first_validation", "kept_attempt"), [(0.5, 1), (0.3, 2)])
def test_after_a_restart_the_attempt_that_validates_better_is_the_teacher(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, first_validation: float, kept_attempt: int
) -> None:
    fields = {"practice_rounds": 2, "validate_every": 2}
    run, trainer, _, start = _phase(tmp_path, monkeypatch, "practice", fields, [0.3], polish_best=0.3)
    earlier = HRLTrainer(trainer.config)
    earlier.worker(earlier.macro_steps[0], earlier.root)
    with torch.no_grad():
        next(next(iter(earlier.workers.values())).net.parameters()).flatten()[0] = start + 100.0
    earlier.chosen_plan = ("x -> y", "target -> goal")
    run.save(earlier, pipe.FIRST_ATTEMPT)
    run.stage_log.attempts.append({"seed": 0, "validation": first_validation})
    kept = run._practice(trainer)
    summary = pipe.StageLog.read(tmp_path).finished["practice"]
    assert summary["attempt"] == kept_attempt and kept.env_steps == trainer.env_steps == 200
    if kept_attempt == 1:
        assert _first_weight(kept) == pytest.approx(start + 100.0)
        assert summary["validation"] == 0.5 and summary["plan"] == ["x -> y", "target -> goal"]
    else:
        assert _first_weight(kept) == pytest.approx(start)  # practice at 0.3 undone: polish's state
        assert summary["validation"] == 0.3


def test_a_restarted_run_discovers_again_and_ends_with_the_attempt_that_validated_better(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fields = {"polish_rounds": 2, "validate_every": 1, "restart_round": 1, "restart_below": 0.5}
    config = profile_config("smoke", inputs="state", pipeline=fields)
    trainer = HRLTrainer(pipe.hierarchy_config(config))
    drag = next(m for m in trainer.macro_steps if m.label == "target -> goal")
    plan = (trainer.macro_steps[0].label, drag.label)
    trainer.worker(trainer.macro_steps[0], trainer.root)
    monkeypatch.setattr(trainer, "planned_sequence", lambda explore=False: [trainer.macro_steps[0], drag])
    monkeypatch.setattr(trainer, "polish", lambda rounds, callback=None, practice=False: [0.0] * rounds)
    first_scores = iter([0.0, 0.3])  # the first attempt: its start, then round 1 (below 0.5: restart)
    seeds = []

    def validate(t: HRLTrainer, episodes: int, ways: int) -> tuple[float, tuple[str, ...]]:
        seeds.append(t.config.seed)
        return (next(first_scores) if t.config.seed == config.seed else 0.1), plan

    monkeypatch.setattr(pipe, "validate", validate)
    run = pipe.Pipeline(tmp_path, config, record=lambda m: None, log=lambda s: None)
    trained_by: list[int] = []  # PPO updates happen in the two discoveries (polish is scripted)
    run.on_ppo_update = lambda key, update, steps: trained_by.append(run.trainer.config.seed)
    final = run.run(trainer)
    log = pipe.StageLog.read(tmp_path)
    assert log.stage == "done" and [a["validation"] for a in log.attempts] == [0.3]
    assert log.finished["discover"]["decisions"] == 6  # the second attempt's own discovery, to the cap
    assert final.iteration == log.attempts[0]["decisions"] + 6 == 12
    assert log.finished["practice"]["attempt"] == 1 and log.finished["practice"]["validation"] == 0.3
    assert final.config.seed == config.seed and final.chosen_plan == plan
    assert set(seeds) == {config.seed, config.seed + pipe.RESTART_SEED_OFFSET}
    restarted = config.seed + pipe.RESTART_SEED_OFFSET
    assert trained_by == sorted(trained_by) and set(trained_by) == {config.seed, restarted}  # the stage's trainer
    assert (tmp_path / "eval.json").is_file()


def test_a_stage_log_without_attempts_reads_as_a_first_attempt(tmp_path: Path) -> None:
    (tmp_path / pipe.STAGE_FILE).write_text('{"stage": "polish", "finished": {}, "phase": {}, "wall_s": {}}')
    assert pipe.StageLog.read(tmp_path).attempts == []
    (tmp_path / pipe.STAGE_FILE).write_text('{"stage": "polish", "attempts": {}}')
    with pytest.raises(pipe.runs.RunDirError, match="'attempts' a list"):
        pipe.StageLog.read(tmp_path)


def test_discovery_ends_at_the_first_way_home_or_the_budget(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for stop_after, budget, expected in ((2, 10**9, 2), (None, 1, 1)):
        config = profile_config("smoke", inputs="state", iterations=5, pipeline={"budget_steps": budget})
        trainer = HRLTrainer(config)

        def step(trainer: HRLTrainer = trainer, stop_after: int | None = stop_after) -> dict[str, Any]:
            trainer.iteration += 1
            trainer.env_steps += 10
            if trainer.iteration == stop_after:
                trainer.goal_paths[("x",)] = [1, 1]
            return {"iteration": trainer.iteration}

        monkeypatch.setattr(trainer, "step", step)
        out = tmp_path / f"run{expected}"
        out.mkdir()
        rows: list[dict] = []
        pipe.Pipeline(out, config, record=rows.append, log=lambda s: None)._discover(trainer)
        assert trainer.iteration == expected and len(rows) == expected
        assert pipe.StageLog.read(out).finished["discover"]["way_home_found"] == (stop_after is not None)


def test_distillation_keeps_a_stage_only_if_it_validates_better(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    config = profile_config("smoke", inputs="vision", pipeline={"distill_stages": 4, "distill_epochs": 3})
    teacher = _trainer()
    calls: list[Any] = []
    scores = iter([0.4, 0.6, 0.6, 0.9])
    layouts: list[str] = []

    def distill(teacher_: HRLTrainer, inputs: str, dcfg: Any, log: Any = None, students: Any = None) -> tuple:
        calls.append((dcfg.own_episodes, students))
        assert dcfg.epochs == 3  # the pipeline's DAgger settings reach every stage
        student = HRLTrainer(profile_config("smoke", inputs="vision"))
        student.env_steps = len(calls)
        return student, {"stage": len(calls)}

    def evaluate(trainer: HRLTrainer, labels: tuple, episodes: int, layout_range: Any) -> EvalResult:
        layouts.append(layout_range.name)
        return EvalResult(list(labels), episodes, next(scores))

    monkeypatch.setattr(pipe, "distill_trainer", distill)
    monkeypatch.setattr(pipe, "evaluate_labels", evaluate)
    run = pipe.Pipeline(tmp_path, config, record=lambda m: None, log=lambda s: None)
    run.stage_log.stage = "distill"
    students = run._distill(teacher)
    assert layouts == ["validation"] * 3  # stage 3 (0.6, no better than 0.6) ends distillation
    assert calls[0] == (0, None) and calls[1][0] > 0 and calls[1][1] is not None  # own starts from stage 2
    assert students.env_steps == 2  # the kept (second) stage's students
    summary = pipe.StageLog.read(tmp_path).finished["distill"]
    assert summary["kept"] == 2 and summary["stages"] == 3 and summary["validation"] == 0.6
    assert (tmp_path / pipe.TEACHER).is_file()


def test_a_finished_run_resumed_with_more_stages_goes_on_distilling_from_its_last_kept_stage(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    teacher = _trainer()
    kept = HRLTrainer(profile_config("smoke", inputs="vision"))
    kept.env_steps = 7
    finished = pipe.Pipeline(tmp_path, profile_config("smoke", inputs="vision"), record=lambda m: None)
    finished.save(teacher, pipe.TEACHER)
    finished.stage_log.stage = "done"
    finished.stage_log.finished = {
        "distill": {"stages": 2, "kept": 2, "validation": 0.5, "validations": [[1, 0.3], [2, 0.5]]},
        "evaluate": {"test_success": 0.4},
    }
    finished.stage_log.wall_s = {"distill": 100.0, "evaluate": 10.0}
    finished.save(kept)
    calls: list[Any] = []
    scores = iter([0.7, 0.6, 0.65])  # stage 3 kept, stage 4 not; then the test evaluation

    def distill(teacher_: HRLTrainer, inputs: str, dcfg: Any, log: Any = None, students: Any = None) -> tuple:
        calls.append((dcfg.seed, dcfg.own_episodes, students.env_steps))
        student = HRLTrainer(profile_config("smoke", inputs="vision"))
        student.env_steps = 10 + len(calls)
        return student, {}

    def evaluate(trainer: HRLTrainer, labels: tuple, episodes: int, layout_range: Any) -> EvalResult:
        return EvalResult(list(labels), episodes, next(scores))

    monkeypatch.setattr(pipe, "distill_trainer", distill)
    monkeypatch.setattr(pipe, "evaluate_labels", evaluate)
    config = profile_config("smoke", inputs="vision", pipeline={"distill_stages": 4})
    resumed = pipe.Pipeline(tmp_path, config, record=lambda m: None, log=lambda s: None)
    final = resumed.run(resumed.load())
    # stage 3 starts from the kept stage-2 students with the seed an uninterrupted run gives it
    assert calls[0] == (config.seed * 100 + 2, config.pipeline.distill_own_episodes, 7)
    assert calls[1][2] == 11 and final.env_steps == 11
    log = pipe.StageLog.read(tmp_path)
    assert log.stage == "done"
    assert log.finished["distill"]["validations"] == [[1, 0.3], [2, 0.5], [3, 0.7], [4, 0.6]]
    assert log.finished["distill"]["kept"] == 3 and log.finished["evaluate"]["test_success"] == 0.65
    assert log.wall_s["distill"] >= 100.0 and log.wall_s["evaluate"] < 10.0
    # a run whose last stage was dropped, or that allows no more stages, stays finished
    for stages in (3, 4):
        again = pipe.Pipeline(
            tmp_path,
            profile_config("smoke", inputs="vision", pipeline={"distill_stages": stages}),
            record=lambda m: None,
            log=lambda s: None,
        )
        again._reopen_distillation()
        assert again.stage_log.stage == "done"


def test_the_stages_of_a_run() -> None:
    assert pipe.stages_for(profile_config("smoke", inputs="vision")) == (
        "discover",
        "polish",
        "practice",
        "distill",
        "evaluate",
        "done",
    )
    assert "distill" not in pipe.stages_for(profile_config("smoke", inputs="state"))
    paper = profile_config("paper_method", inputs="vision")
    assert "distill" not in pipe.stages_for(paper) and pipe.hierarchy_config(paper).inputs == "vision"
    assert pipe.hierarchy_config(profile_config("quick")).inputs == "state"
