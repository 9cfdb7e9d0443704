"""``flatland-train``: pick where the trainer comes from, run the manager's decisions (and
``--polish``), write metrics, checkpoints, the sequence and the summary, then evaluate."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from flatland_tools.cli.common import default_out
from flatland_tools.cli.run_sources import distill_from_run, init_from_run, new_run, resume_run, train_flat_baseline
from flatland_tools.cli.train_args import check_flags, train_parser


def train_main(argv: list[str] | None = None) -> None:
    """``flatland-train``: see ``--help``."""
    args = train_parser().parse_args(argv)
    check_flags(args)
    import torch

    from flatland_tools import runs

    torch.set_num_threads(max(1, args.threads))
    if args.baseline == "flat":
        train_flat_baseline(args, args.out or default_out(args), runs)
        return
    if args.distill_from is not None:
        trainer, out = distill_from_run(args, runs)
    elif args.resume:
        trainer, out = resume_run(args, runs)
    elif args.init_from is not None:
        trainer, out = init_from_run(args, runs)
    else:
        trainer, out = new_run(args, runs)
    run_training(trainer, trainer.config, out, args, runs)
    if not args.no_eval:
        evaluate_and_report(trainer, out, runs)


def wall_so_far(out: Path, runs: Any) -> float:
    """Seconds a resumed run had trained: its last kept metrics row (a killed run has no summary yet)."""
    rows = runs.read_metrics(out)
    last = float(rows[-1]["wall_s"]) if rows else 0.0
    done = float(runs.read_json(out / runs.SUMMARY)["wall_s"]) if (out / runs.SUMMARY).exists() else 0.0
    return max(last, done)


def run_training(trainer: Any, config: Any, out: Path, args: Any, runs: Any) -> None:
    from tqdm import tqdm

    from flatland_tools.agents.checkpoint import trainer_state_dict as state_dict

    log = runs.MetricsLog(out)
    if args.resume:
        log.truncate_after(trainer.iteration)
    start = time.perf_counter()
    wall_before = wall_so_far(out, runs) if args.resume else 0.0
    rates: dict[str, float] = {}
    bar = tqdm(total=config.iterations, initial=trainer.iteration, desc="manager", unit="decision", dynamic_ncols=True)

    def record(metrics: dict[str, Any]) -> None:
        metrics["wall_s"] = round(wall_before + time.perf_counter() - start, 2)
        log.write(metrics)
        rates[metrics["macro_step"]] = metrics["worker_success"]
        best = sorted(rates.items(), key=lambda kv: -kv[1])[:3]
        bar.set_postfix_str(" ".join(f"{k}:{v:.0%}" for k, v in best) + f" steps={trainer.env_steps}")
        bar.update(1)
        if trainer.iteration % max(1, args.checkpoint_every) == 0 or trainer.iteration == config.iterations:
            runs.save_checkpoint(out, state_dict(trainer))

    try:
        while trainer.iteration < config.iterations:
            metrics = trainer.step()
            record(metrics)
            if args.stop_at_goal and metrics["goal"]:
                print(f"\nfirst goal at decision {trainer.iteration}; stopping (--stop-at-goal)")
                break
        if args.polish:
            trainer.polish(args.polish, record)
            runs.save_checkpoint(out, state_dict(trainer))
    except KeyboardInterrupt:
        runs.save_checkpoint(out, state_dict(trainer))
        print(f"\ninterrupted: checkpoint saved at iteration {trainer.iteration}; resume with --resume")
        raise SystemExit(130) from None
    finally:
        bar.close()
        log.close()
    sequence = [m.label for m in trainer.sequence()]
    planned = trainer.planned_sequence()
    runs.write_json(
        out / runs.SEQUENCE,
        {
            "sequence": sequence,
            "manager_greedy": [m.label for m in trainer.greedy_sequence()],
            "planned": [m.label for m in planned] if planned else None,
            "ways_home": [  # with chained polish: the fraction of layouts each round brought home
                {"plan": list(plan), "chained_home": rounds} for plan, rounds in trainer.plan_tallies.items()
            ],
        },
    )
    runs.write_json(
        out / runs.SUMMARY,
        {
            "iterations": trainer.iteration,
            "env_steps": trainer.env_steps,
            "wall_s": round(wall_before + time.perf_counter() - start, 2),
            "novel_states": len(trainer.novelty),
            "sequence": sequence,
            "workers": {k: {"steps": w.steps, "success": w.success[-1:]} for k, w in trainer.workers.items()},
        },
    )
    print(f"learned sequence: {' | '.join(sequence)}")


def evaluate_and_report(trainer: Any, out: Path, runs: Any) -> None:
    from flatland_tools.agents.evaluate import LearnedWorker, evaluate_sequence

    sequence = trainer.sequence()
    worker = LearnedWorker(trainer.workers, trainer.config.frame_stack, trainer.worker_key)
    result = evaluate_sequence(trainer.config, sequence, worker, trainer.config.eval_episodes, seed=10_000)
    runs.write_json(out / "eval.json", result.to_dict())
    print(f"evaluation over {result.episodes} episodes: overall success {result.overall_success:.0%}")
    for label, rate in zip(result.sequence, result.subtask_success, strict=True):
        print(f"  {label:28s} {rate:.0%}")
