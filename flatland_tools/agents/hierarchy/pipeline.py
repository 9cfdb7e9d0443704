"""The unattended pipeline behind ``flatland-train``: stages in order, each resumable, and every
choice the pipeline makes by itself measured on the validation layouts.

Stages (`stages_for`):

1. ``discover``: the manager's decisions, training the hierarchy's workers (state inputs unless
   ``pipeline.teacher_inputs="same"``), until a first way home is found, the decision cap
   (``iterations``) or the env-step budget (``pipeline.budget_steps``).
2. ``polish``: chained polish rounds along the plan, each checkpointed. Every ``validate_every``
   rounds, and at the last (the round cap or the env-step budget), the best ways home are run on
   validation layouts; the best measured state of the run is kept (checkpoint ``best.pt``) and
   restored when the phase ends (early at ``target_success``). A run still validating below
   ``restart_below`` at round ``restart_round`` starts over once, from discovery, with new networks
   and another seed (its best state kept in ``attempt-1.pt``).
3. ``practice``: the same with practice (every worker along the plan trains each round); what it
   gives is kept only where validation improves on polish's best, so practice that hurts is undone.
   The env-step budget ends practice only after ``practice_min_rounds``.
   After a restart, the attempt that validates better is the teacher.
4. ``distill`` (pixel runs with a state teacher): DAgger stages into the run's pixel inputs; a stage
   is kept only if validation improves, else distillation ends. A finished run resumed with more
   stages allowed goes on from its last kept stage.
5. ``evaluate``: the final agent on the test layouts, for reporting only (``eval.json``).

Nothing here names the T or any macro-step; the test layouts are read by ``evaluate`` alone.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from flatland_tools import runs
from flatland_tools.agents.config import HRLConfig
from flatland_tools.agents.hierarchy.checkpoint import load_trainer, trainer_state_dict
from flatland_tools.agents.hierarchy.distill import DistillConfig, distill_trainer
from flatland_tools.agents.hierarchy.evaluate import EvalResult, LearnedWorker, evaluate_sequence
from flatland_tools.agents.hierarchy.stage_log import STAGE_FILE, STAGES, StageLog
from flatland_tools.agents.hierarchy.trainer import HRLTrainer
from flatland_tools.spec.layout_ranges import TEST, VALIDATION, LayoutRange

TEACHER = "checkpoints/teacher.pt"
BEST = "checkpoints/best.pt"
FIRST_ATTEMPT = "checkpoints/attempt-1.pt"
RESTART_SEED_OFFSET = 1_000_000
"""Added to the run's seed for the hierarchy of a restarted run (`PipelineConfig.restart_round`)."""

Record = Callable[[dict[str, Any]], None]


def stages_for(config: HRLConfig) -> tuple[str, ...]:
    """The stages a run of `config` goes through (distillation only for pixel runs with a state teacher)."""
    distils = config.inputs != "state" and config.pipeline.teacher_inputs == "state"
    return tuple(s for s in STAGES if s != "distill" or distils)


def hierarchy_config(config: HRLConfig) -> HRLConfig:
    """The config the hierarchy trains with: the run's, with the teacher's inputs."""
    inputs = config.inputs if config.pipeline.teacher_inputs == "same" else "state"
    return dataclasses.replace(config, inputs=inputs)


def found_way_home(trainer: HRLTrainer) -> bool:
    """Whether any decision so far brought the target home."""
    return any(wins > 0 for wins, _ in trainer.goal_paths.values())


# -- measuring ------------------------------------------------------------------------------------


def evaluate_labels(trainer: HRLTrainer, labels: tuple[str, ...], episodes: int, layouts: LayoutRange) -> EvalResult:
    """`trainer`'s workers running the macro-steps `labels` on the first `episodes` layouts of `layouts`."""
    by_label = {m.label: m for m in trainer.macro_steps}
    worker = LearnedWorker(trainer.workers, trainer.config.frame_stack, trainer.worker_key)
    sequence = [by_label[label] for label in labels]
    return evaluate_sequence(trainer.config, sequence, worker, episodes, seed=layouts.seed(0))


def validate(trainer: HRLTrainer, episodes: int, ways: int) -> tuple[float, tuple[str, ...] | None]:
    """The best validation success among `trainer`'s candidate plans (up to `ways` ways home, or
    the DDQN's greedy sequence with ``plan="greedy"``) and that plan; (0, None) without one."""
    if trainer.config.plan == "greedy":
        candidates = [tuple(m.label for m in trainer.greedy_sequence())]
    else:
        candidates = trainer.candidate_ways(ways)
    best, best_plan = 0.0, None
    for plan in candidates:
        score = evaluate_labels(trainer, plan, episodes, VALIDATION).overall_success
        if best_plan is None or score > best:
            best, best_plan = score, plan
    return best, best_plan


class Pipeline:
    """Runs the stages of one run directory `out`, saving after every step so `--resume` can go on."""

    def __init__(self, out: Path, config: HRLConfig, record: Record, log: Callable[[str], None] = print) -> None:
        self.out, self.config, self.record, self.log = out, config, record, log
        self.stages = stages_for(config)
        self.on_ppo_update: Callable[[str, dict[str, Any], int], None] | None = None
        """Set on every trainer the stages run (see `HRLTrainer.on_ppo_update`)."""
        self.trainer: HRLTrainer | None = None
        """The trainer of the stage in progress (stages may replace it: a restored best state, a restart)."""
        self.stage_log = StageLog.read(out) if (out / STAGE_FILE).is_file() else StageLog()
        self._clock = time.perf_counter()

    # bookkeeping

    def _tick(self) -> None:
        """Add the time since the last tick to the stage in progress."""
        now = time.perf_counter()
        stage = self.stage_log.stage
        self.stage_log.wall_s[stage] = round(self.stage_log.wall_s.get(stage, 0.0) + now - self._clock, 2)
        self._clock = now

    def save(self, trainer: HRLTrainer | None = None, path: str = runs.CHECKPOINT) -> None:
        """Checkpoint `trainer` (if given) at `path`, then ``stage.json`` (in that order, so the record
        never points past what is saved)."""
        self._tick()
        if trainer is not None:
            runs.save_checkpoint(self.out, trainer_state_dict(trainer), path)
        self.stage_log.write(self.out)

    def _finish(self, stage: str, trainer: HRLTrainer | None, summary: dict[str, Any]) -> None:
        self._tick()
        self.stage_log.finished[stage] = {
            **summary,
            "wall_s": self.stage_log.wall_s.get(stage, 0.0),
            "env_steps": None if trainer is None else trainer.env_steps,
        }
        following = self.stages[self.stages.index(stage) + 1]
        self.stage_log.stage, self.stage_log.phase = following, {}
        self.save(trainer)
        shown = ", ".join(f"{k} {v}" for k, v in summary.items() if not isinstance(v, dict | list))
        self.log(f"stage {stage} done in {self.stage_log.wall_s.get(stage, 0.0):.0f} s: {shown}")

    def load(self, path: str = runs.CHECKPOINT) -> HRLTrainer:
        """The trainer saved at `path`, on the run's device (`HRLConfig.device`, maybe changed on resume)."""
        state = runs.load_checkpoint(self.out, path)
        return load_trainer(state, f"checkpoint {self.out / path}", device=self.config.device)

    # the stages

    def run(self, trainer: HRLTrainer) -> HRLTrainer:
        """Every stage from the one in progress to the end; returns the final agent."""
        self._reopen_distillation()
        while self.stage_log.stage != "done":
            stage = self.stage_log.stage
            trainer.on_ppo_update = self.on_ppo_update
            self.trainer = trainer
            trainer = getattr(self, f"_{stage}")(trainer)
        return trainer

    def _discover(self, trainer: HRLTrainer) -> HRLTrainer:
        cfg = trainer.config
        budget = min(cfg.pipeline.budget_steps, cfg.pipeline.discover_steps)
        stop = cfg.pipeline.stop_at_way_home
        before = self.stage_log.attempts[-1]["decisions"] if self.stage_log.attempts else 0  # a restart's
        while (
            trainer.iteration - before < cfg.iterations
            and trainer.env_steps < budget
            and not (stop and found_way_home(trainer))
        ):
            self.record(trainer.step())
            self.save(trainer)
        found = found_way_home(trainer)
        self._finish("discover", trainer, {"decisions": trainer.iteration - before, "way_home_found": found})
        return trainer

    def _polish(self, trainer: HRLTrainer) -> HRLTrainer:
        return self._phase("polish", trainer, trainer.config.pipeline.polish_rounds, practice=False)

    def _practice(self, trainer: HRLTrainer) -> HRLTrainer:
        p = trainer.config.pipeline
        return self._phase("practice", trainer, p.practice_rounds, practice=True, min_rounds=p.practice_min_rounds)

    def _phase(
        self, stage: str, trainer: HRLTrainer, max_rounds: int, practice: bool, min_rounds: int = 0
    ) -> HRLTrainer:
        """Polish rounds (with or without practice), validated every ``validate_every`` rounds and at
        the last, keeping the best validated state in ``best.pt``; ends at `max_rounds`, the budget
        (checked after every round, from round `min_rounds` on), or ``target_success``."""
        p = trainer.config.pipeline
        phase = self.stage_log.phase
        if not phase:
            before = self.stage_log.finished.get("polish", {}).get("validation")
            if before is None:  # measure where the phase starts (polish's best is practice's start)
                before, plan = validate(trainer, p.validation_episodes, p.ways_validated)
                trainer.chosen_plan = plan
            phase.update({"rounds": 0, "best": before, "best_round": 0, "validations": [[0, before]]})
            self.save(trainer, BEST)
            self.save(trainer)
        can_polish = trainer.planned_sequence(explore=True) is not None
        while (
            can_polish
            and phase["rounds"] < max_rounds
            and (trainer.env_steps < p.budget_steps or phase["rounds"] < min_rounds)
            and phase["best"] < p.target_success
        ):
            # one round at a time, saved, so that --resume repeats at most the round interrupted
            trainer.polish(1, self.record, practice=practice)
            phase["rounds"] += 1
            budget_spent = trainer.env_steps >= p.budget_steps and phase["rounds"] >= min_rounds
            ends = phase["rounds"] >= max_rounds or budget_spent
            if phase["rounds"] % p.validate_every == 0 or ends:
                score, plan = validate(trainer, p.validation_episodes, p.ways_validated)
                trainer.chosen_plan = plan
                phase["validations"].append([phase["rounds"], score])
                if score > phase["best"]:
                    phase.update({"best": score, "best_round": phase["rounds"]})
                    self.save(trainer, BEST)
                if not practice and self._stuck(phase):
                    return self._restart(trainer)
            self.save(trainer)
        trainer = self._restored(BEST, trainer)
        summary = {
            "rounds": phase["rounds"],
            "validation": phase["best"],
            "kept_round": phase["best_round"],
            "plan": list(trainer.chosen_plan or ()),
            "validations": phase["validations"],
        }
        if practice and self.stage_log.attempts:
            trainer, summary = self._better_attempt(trainer, summary)
        self._finish(stage, trainer, summary)
        return trainer

    def _restored(self, path: str, current: HRLTrainer) -> HRLTrainer:
        """The trainer saved at `path`, with `current`'s env-step and decision counts: the undone
        rounds' steps were spent all the same, and metrics.csv's rows (which ``--resume`` cuts at the
        checkpoint's decision count) stay numbered in order."""
        restored = self.load(path)
        restored.on_ppo_update = self.on_ppo_update
        restored.env_steps, restored.iteration = current.env_steps, current.iteration
        return restored

    def _stuck(self, phase: dict[str, Any]) -> bool:
        """Whether polish has reached `restart_round` still below `restart_below` in a first attempt."""
        p = self.config.pipeline
        first = not self.stage_log.attempts
        return first and 0 < p.restart_round <= phase["rounds"] and phase["best"] < p.restart_below

    def _restart(self, trainer: HRLTrainer) -> HRLTrainer:
        """Keep this attempt's best state in `FIRST_ATTEMPT` and start over at discovery with a new
        hierarchy (another seed) that goes on counting the run's env steps and decisions."""
        phase = self.stage_log.phase
        runs.save_checkpoint(self.out, runs.load_checkpoint(self.out, BEST), FIRST_ATTEMPT)
        self.stage_log.attempts.append(
            {
                "seed": trainer.config.seed,
                "validation": phase["best"],
                "env_steps": trainer.env_steps,
                "decisions": trainer.iteration,
                "polish_validations": phase["validations"],
                "finished": self.stage_log.finished,
            }
        )
        seed = self.config.seed + RESTART_SEED_OFFSET * len(self.stage_log.attempts)
        fresh = HRLTrainer(HRLConfig.from_dict({**trainer.config.to_dict(), "seed": seed}))
        # the run's counts go on: the budget counts both attempts, metrics.csv rows and --resume too
        fresh.env_steps, fresh.iteration = trainer.env_steps, trainer.iteration
        fresh.on_ppo_update = self.on_ppo_update
        self._tick()
        self.stage_log.stage, self.stage_log.finished, self.stage_log.phase = "discover", {}, {}
        self.save(fresh)
        self.log(
            f"polish validated {phase['best']:.0%} at best by round {phase['rounds']}: "
            f"starting over from discovery with seed {seed} ({trainer.env_steps:,} env steps used)"
        )
        return fresh

    def _better_attempt(self, trainer: HRLTrainer, summary: dict[str, Any]) -> tuple[HRLTrainer, dict[str, Any]]:
        """After a restart: the first attempt's state instead of `trainer` if it validated better."""
        first = self.stage_log.attempts[0]
        if first["validation"] <= summary["validation"]:
            return trainer, {**summary, "attempt": 2}
        kept = self._restored(FIRST_ATTEMPT, trainer)
        self.log(f"the first attempt validated better ({first['validation']:.0%}): it is the teacher")
        plan = list(kept.chosen_plan or ())
        return kept, {**summary, "validation": first["validation"], "plan": plan, "attempt": 1}

    def _reopen_distillation(self) -> None:
        """A finished run whose config now allows more DAgger stages (``--resume --config``) goes on
        distilling from its last stage, as if it had been stopped there, when that stage was kept and
        validated below `PipelineConfig.target_success`; its evaluation is then made again."""
        log, p = self.stage_log, self.config.pipeline
        done = log.finished.get("distill")
        if log.stage not in ("evaluate", "done") or done is None or "distill" not in self.stages:
            return
        if (
            done["kept"] < done["stages"]
            or done["stages"] >= p.distill_stages
            or done["validation"] >= p.target_success
        ):
            return
        log.phase = {k: done[k] for k in ("stages", "kept", "validations")} | {"best": done["validation"]}
        log.stage = "distill"
        for stage in ("evaluate", "done"):
            log.finished.pop(stage, None)
            log.wall_s.pop(stage, None)  # the evaluation is made again; its time counts once
        self.log(f"distillation goes on after stage {done['stages']} (up to {p.distill_stages} stages)")
        self.save()

    def _distill(self, teacher: HRLTrainer) -> HRLTrainer:
        """DAgger stages from the state teacher into the run's inputs; a stage whose students validate
        no better than the last kept ones is dropped and ends distillation."""
        p = self.config.pipeline
        phase = self.stage_log.phase
        if not phase:
            phase.update({"stages": 0, "kept": 0, "best": -1.0, "validations": []})
            self.save(teacher, TEACHER)
        else:
            teacher = self.load(TEACHER)
        students = self.load() if phase["kept"] > 0 else None
        plan = tuple(m.label for m in teacher.sequence())
        while phase["stages"] < p.distill_stages and phase["best"] < p.target_success:
            dcfg = DistillConfig(
                rounds=p.distill_rounds,
                steps_per_round=p.distill_steps,
                seed=self.config.seed * 100 + phase["stages"],
                processes=p.distill_processes,
                own_episodes=p.distill_own_episodes if students is not None else 0,
                epochs=p.distill_epochs,
                final_epochs=p.distill_final_epochs,
                buffer_size=p.distill_buffer,
                stop_success=p.distill_stop_success,
            )
            candidate, report = distill_trainer(teacher, self.config.inputs, dcfg, log=self.log, students=students)
            score = evaluate_labels(candidate, plan, p.validation_episodes, VALIDATION).overall_success
            phase["stages"] += 1
            phase["validations"].append([phase["stages"], score])
            runs.write_json(self.out / f"distill-{phase['stages']}.json", report)
            if score <= phase["best"]:
                self.log(f"DAgger stage {phase['stages']}: validation {score:.0%}, not better; distillation ends")
                self.save()
                break
            students, phase["best"], phase["kept"] = candidate, score, phase["stages"]
            self.log(f"DAgger stage {phase['stages']}: validation {score:.0%}, kept")
            self.save(students)
        self._finish(
            "distill",
            students,
            {
                "stages": phase["stages"],
                "kept": phase["kept"],
                "validation": phase["best"],
                "validations": phase["validations"],
            },
        )
        return students

    def _evaluate(self, trainer: HRLTrainer) -> HRLTrainer:
        """The agent's sequence, and the DDQN's greedy one beside it, on the test layouts."""
        episodes = self.config.pipeline.test_episodes
        sequence = tuple(m.label for m in trainer.sequence())
        greedy = tuple(m.label for m in trainer.greedy_sequence())
        result = evaluate_labels(trainer, sequence, episodes, TEST)
        greedy_result = result if greedy == sequence else evaluate_labels(trainer, greedy, episodes, TEST)
        runs.write_json(
            self.out / "eval.json",
            {
                **result.to_dict(),
                "layouts": TEST.name,
                "first_seed": TEST.seed(0),
                "manager_greedy": greedy_result.to_dict(),
            },
        )
        self._finish(
            "evaluate",
            trainer,
            {"test_success": result.overall_success, "greedy_test_success": greedy_result.overall_success},
        )
        return trainer
