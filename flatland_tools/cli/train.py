"""``flatland-train``: build or resume the run, then let the pipeline (`agents/hierarchy/pipeline.py`) run
its stages, writing metrics, checkpoints, the stage record, the sequence and the summary."""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from flatland_tools.cli.run_sources import init_from_run, new_run, release_locks, resume_run, train_flat_baseline
from flatland_tools.cli.train_args import check_flags, train_parser

if TYPE_CHECKING:
    from flatland_tools.agents.config import HRLConfig
    from flatland_tools.agents.hierarchy.pipeline import Pipeline
    from flatland_tools.agents.hierarchy.trainer import HRLTrainer


def train_main(argv: list[str] | None = None) -> None:
    """``flatland-train``: see ``--help``."""
    args = train_parser().parse_args(argv)
    check_flags(args)
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        _train(args)
    finally:
        release_locks()
        signal.signal(signal.SIGTERM, previous)


def _train(args: argparse.Namespace) -> None:
    import torch

    torch.set_num_threads(1)
    if args.baseline == "flat":
        train_flat_baseline(args)
        return
    if args.resume:
        config, trainer, out = resume_run(args)
    elif args.init_from is not None:
        config, trainer, out = init_from_run(args)
    else:
        config, trainer, out = new_run(args)
    torch.set_num_threads(max(1, config.torch_threads))
    run_pipeline(config, trainer, out, args.resume)


def _terminate(signum: int, frame: object) -> None:
    """SIGTERM ends a run as Ctrl-C does: saved, resumable, its child processes stopped."""
    raise KeyboardInterrupt


def run_pipeline(config: HRLConfig, trainer: HRLTrainer, out: Path, resumed: bool) -> None:
    """Every stage from the one the run is at, with a progress bar of manager decisions; Ctrl-C saves
    and exits 130 (``--resume`` goes on)."""
    from tqdm import tqdm

    from flatland_tools import runs
    from flatland_tools.agents.hierarchy.pipeline import Pipeline

    log = runs.MetricsLog(out)
    if resumed:
        log.truncate_after(trainer.iteration)
    bar = tqdm(initial=trainer.iteration, desc="decisions", unit="decision", dynamic_ncols=True, mininterval=1)
    inner = tqdm(desc="worker", unit="step", position=1, leave=False, dynamic_ncols=True, mininterval=1)
    pipeline = Pipeline(out, config, record=lambda m: None, log=bar.write)
    start, wall_before = time.perf_counter(), sum(pipeline.stage_log.wall_s.values())

    def record(metrics: dict[str, Any]) -> None:
        metrics["wall_s"] = round(wall_before + time.perf_counter() - start, 2)
        log.write(metrics)
        bar.set_description(pipeline.stage_log.stage)
        success = metrics["worker_success"]
        bar.set_postfix_str(f"{metrics['macro_step']}: {success:.0%} steps={metrics['env_steps']}")
        bar.update(1)

    def ppo_update(worker: str, update: dict[str, Any], chunk_steps: int) -> None:
        if update["update"] == 1:
            inner.reset(total=chunk_steps)
            inner.set_description(f"PPO {worker}")
        inner.update(update["global_step"] - inner.n)
        inner.set_postfix_str(f"{update['steps_per_second']:.0f} steps/s")
        current = pipeline.trainer or trainer  # the stage's own: stages replace the trainer they start with
        log.write_worker_update(worker, update, current.env_steps + update["global_step"])

    pipeline.record = record
    pipeline.on_ppo_update = ppo_update
    try:
        trainer = pipeline.run(trainer)
    except KeyboardInterrupt:
        pipeline.save()
        inner.close()
        bar.close()
        print(f"interrupted in stage {pipeline.stage_log.stage}: resume with --resume --out {out}", file=sys.stderr)
        raise SystemExit(130) from None
    finally:
        inner.close()
        bar.close()
        log.close()
    write_outcome(trainer, pipeline, out)


def write_outcome(trainer: HRLTrainer, pipeline: Pipeline, out: Path) -> None:
    """``sequence.json`` and ``summary.json`` of a finished run, and its result on the test layouts."""
    from flatland_tools import runs

    sequence = [m.label for m in trainer.sequence()]
    runs.write_json(
        out / runs.SEQUENCE,
        {
            "sequence": sequence,
            "manager_greedy": [m.label for m in trainer.greedy_sequence()],
            "ways_home": [{"plan": list(p), "chained_home": r} for p, r in trainer.plan_tallies.items()],
        },
    )
    stages = pipeline.stage_log
    result = stages.finished.get("evaluate", {})
    runs.write_json(
        out / runs.SUMMARY,
        {
            "iterations": trainer.iteration,
            "env_steps": trainer.env_steps,
            "wall_s": round(sum(stages.wall_s.values()), 2),
            "wall_s_per_stage": stages.wall_s,
            "novel_states": len(trainer.novelty),
            "sequence": sequence,
            "test_success": result.get("test_success"),
            "greedy_test_success": result.get("greedy_test_success"),
            "workers": {k: {"steps": w.steps, "success": w.success[-1:]} for k, w in trainer.workers.items()},
        },
    )
    print(f"sequence: {' | '.join(sequence)}")
    success, minutes = result.get("test_success"), sum(stages.wall_s.values()) / 60
    if success is not None:
        print(f"success on {pipeline.config.pipeline.test_episodes} test layouts: {success:.0%} ({minutes:.1f} min)")
