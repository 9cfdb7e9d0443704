"""Command-line entry points: ``flatland-train``, ``flatland-eval``, ``flatland-play``."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

BACKENDS = ("pymunk", "pybullet")
INPUTS = ("vision+proprio", "vision", "state")


def _train_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="flatland-train",
        description="Train the hierarchical agent (DDQN manager + PPO workers) and write a run directory.",
    )
    p.add_argument("--backend", choices=BACKENDS, default="pymunk")
    p.add_argument("--inputs", choices=INPUTS, default="vision+proprio")
    p.add_argument("--profile", choices=("smoke", "quick", "paper"), default="quick")
    p.add_argument("--scene", default="paper_t_tool", help="preset name or .json/.toml scene file")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None, help="run directory (default runs/<profile>-<inputs>-s<seed>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--config", type=Path, default=None, help="JSON file of HRLConfig overrides")
    p.add_argument("--iterations", type=int, default=None, help="manager decisions (overrides the profile)")
    p.add_argument("--checkpoint-every", type=int, default=1, help="manager decisions between checkpoints")
    p.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest on 2 shared cores)")
    p.add_argument("--no-eval", action="store_true", help="skip the evaluation at the end")
    p.add_argument(
        "--baseline",
        choices=("flat",),
        default=None,
        help="train the flat PPO baseline on the whole task instead, with the profile's env-step budget",
    )
    return p


def _fail(message: str) -> None:
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(2)


def _resolve_config(args: argparse.Namespace) -> Any:
    from flatland_tools.agents.hrl import profile_config

    overrides: dict[str, Any] = {}
    if args.config is not None:
        if not args.config.is_file():
            _fail(f"--config {args.config} does not exist")
        try:
            overrides = json.loads(args.config.read_text())
        except json.JSONDecodeError as exc:
            _fail(f"--config {args.config} is not valid JSON: {exc}")
    overrides.update(
        {
            "backend": args.backend,
            "inputs": args.inputs,
            "seed": args.seed,
            "scene": args.scene,
            "torch_threads": args.threads,
        }
    )
    if args.iterations is not None:
        overrides["iterations"] = args.iterations
    try:
        return profile_config(args.profile, **overrides)
    except (TypeError, ValueError) as exc:
        _fail(str(exc))


def train_main(argv: list[str] | None = None) -> None:
    """``flatland-train``: see ``--help``."""
    args = _train_parser().parse_args(argv)
    import torch

    from flatland_tools import runs
    from flatland_tools.agents.checkpoint import load_trainer, trainer_state_dict
    from flatland_tools.agents.hrl import HRLTrainer

    torch.set_num_threads(max(1, args.threads))
    out: Path = args.out or Path("runs") / f"{args.profile}-{args.inputs.replace('+', '_')}-s{args.seed}"
    if args.baseline == "flat":
        _train_flat(args, out, runs)
        return
    if args.resume:
        try:
            trainer = load_trainer(runs.load_checkpoint(out))
        except (runs.RunDirError, ValueError) as exc:
            _fail(f"cannot resume: {exc}")
        config = trainer.config
        config.torch_threads = args.threads
        if args.iterations is not None:
            config.iterations = args.iterations
    else:
        if (out / runs.CHECKPOINT).exists():
            _fail(f"{out} already holds a run; pass --resume to continue it or choose another --out")
        config = _resolve_config(args)
        trainer = HRLTrainer(config)
        out.mkdir(parents=True, exist_ok=True)
        runs.write_json(out / runs.CONFIG, config.to_dict())
    _run_training(trainer, config, out, args, runs, trainer_state_dict)
    if not args.no_eval:
        _evaluate_and_report(trainer, out, runs)


def _train_flat(args: argparse.Namespace, out: Path, runs: Any) -> None:
    from flatland_tools.agents.flat import train_flat

    if (out / "flat_summary.json").exists():
        _fail(f"{out} already holds a flat baseline run; choose another --out")
    config = _resolve_config(args)
    out.mkdir(parents=True, exist_ok=True)
    runs.write_json(out / runs.CONFIG, {**config.to_dict(), "baseline": "flat"})
    result = train_flat(config)
    runs.save_checkpoint(out, {"format": "flatland_tools.flat/1", "net": result.pop("net")})
    runs.write_json(out / "flat_summary.json", result)
    print(json.dumps(result, indent=2))


def _run_training(trainer: Any, config: Any, out: Path, args: Any, runs: Any, state_dict: Any) -> None:
    from tqdm import tqdm

    log = runs.MetricsLog(out)
    if args.resume:
        log.truncate_after(trainer.iteration)
    start = time.perf_counter()
    wall_before = float(runs.read_json(out / runs.SUMMARY)["wall_s"]) if (out / runs.SUMMARY).exists() else 0.0
    rates: dict[str, float] = {}
    bar = tqdm(total=config.iterations, initial=trainer.iteration, desc="manager", unit="decision", dynamic_ncols=True)
    try:
        while trainer.iteration < config.iterations:
            metrics = trainer.step()
            metrics["wall_s"] = round(wall_before + time.perf_counter() - start, 2)
            log.write(metrics)
            rates[metrics["macro_step"]] = metrics["worker_success"]
            best = sorted(rates.items(), key=lambda kv: -kv[1])[:3]
            bar.set_postfix_str(" ".join(f"{k}:{v:.0%}" for k, v in best) + f" steps={trainer.env_steps}")
            bar.update(1)
            if trainer.iteration % max(1, args.checkpoint_every) == 0 or trainer.iteration == config.iterations:
                runs.save_checkpoint(out, state_dict(trainer))
    except KeyboardInterrupt:
        runs.save_checkpoint(out, state_dict(trainer))
        print(f"\ninterrupted: checkpoint saved at iteration {trainer.iteration}; resume with --resume")
        raise SystemExit(130) from None
    finally:
        bar.close()
        log.close()
    sequence = [m.label for m in trainer.greedy_sequence()]
    runs.write_json(out / runs.SEQUENCE, {"sequence": sequence})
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


def _evaluate_and_report(trainer: Any, out: Path, runs: Any) -> None:
    from flatland_tools.agents.evaluate import LearnedWorker, evaluate_sequence

    sequence = trainer.greedy_sequence()
    worker = LearnedWorker(trainer.workers, trainer.config.frame_stack)
    result = evaluate_sequence(trainer.config, sequence, worker, trainer.config.eval_episodes, seed=10_000)
    runs.write_json(out / "eval.json", result.to_dict())
    print(f"evaluation over {result.episodes} episodes: overall success {result.overall_success:.0%}")
    for label, rate in zip(result.sequence, result.subtask_success, strict=True):
        print(f"  {label:28s} {rate:.0%}")


def play_main(argv: list[str] | None = None) -> None:
    """``flatland-play``: run the scripted oracle's T plan once and write a GIF, a film strip and a report."""
    p = argparse.ArgumentParser(prog="flatland-play", description=play_main.__doc__)
    p.add_argument("--backend", choices=BACKENDS, default="pymunk")
    p.add_argument("--scene", default="paper_t_tool")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("runs/oracle-demo"))
    args = p.parse_args(argv)
    from flatland_tools.demo import oracle_demo

    try:
        summary = oracle_demo(args.scene, args.backend, args.seed, args.out)
    except (ValueError, ModuleNotFoundError) as exc:
        _fail(str(exc))
    print(json.dumps(summary, indent=2))


def eval_main(argv: list[str] | None = None) -> None:
    """``flatland-eval``: evaluate run directories (see ``--help``)."""
    from flatland_tools.report.evaluate_cli import main

    main(argv)
