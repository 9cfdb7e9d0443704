"""Command-line entry points: ``flatland-train``, ``flatland-eval``, ``flatland-play``.

``flatland-train`` starts a run (``--out``), continues one (``--resume``), starts one from another
run's checkpoint (``--init-from RUN_DIR``: fine-tuning, e.g. on another ``--backend``) or trains the
flat PPO baseline (``--baseline flat``). Bad input (a missing or corrupt run, flags that contradict
the checkpoint) stops with a message naming both values and exit code 2, with nothing written.
``flatland-eval`` lives in `flatland_tools.report.evaluate_cli`.
"""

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
PROFILES = ("smoke", "quick", "paper")
DEFAULTS = {"backend": "pymunk", "inputs": "vision+proprio", "scene": "paper_t_tool", "seed": 0, "profile": "quick"}
"""Defaults of the flags that default to None, so that an explicitly passed value can be told apart."""
SETTINGS = ("backend", "inputs", "scene", "seed")
"""Run settings a flag sets; with --resume or --init-from, an explicit one is checked or applied."""


def _train_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="flatland-train",
        description=(
            "Train the hierarchical agent (DDQN manager + PPO workers) and write a run directory. "
            "--resume continues the run in --out; --init-from RUN_DIR starts a new run (fine-tuning, "
            "e.g. on another --backend) from RUN_DIR's manager, novelty counts and worker networks."
        ),
    )
    src = "; with --init-from: the source run's"
    p.add_argument("--backend", choices=BACKENDS, default=None, help=f"physics engine (default pymunk{src})")
    p.add_argument("--inputs", choices=INPUTS, default=None, help=f"worker observations (default vision+proprio{src})")
    p.add_argument("--profile", choices=PROFILES, default=None, help="budget preset (default quick)")
    p.add_argument("--scene", default=None, help=f"preset name or .json/.toml scene file (default paper_t_tool{src})")
    p.add_argument("--seed", type=int, default=None, help="default 0 (with --init-from: the source run's)")
    p.add_argument("--out", type=Path, default=None, help="run directory (default runs/<profile>-<inputs>-s<seed>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument(
        "--init-from",
        type=Path,
        default=None,
        metavar="RUN_DIR",
        help=(
            "start a new run from RUN_DIR's checkpoint: its config with this command's --backend, "
            "--profile, --config, --seed and --iterations applied; manager (epsilon stays decayed), "
            "novelty counts and worker networks carried over; start states, edges and competence "
            "re-measured. --scene/--inputs, if given, must match RUN_DIR's (default --out "
            "runs/<RUN_DIR name>-ft-<backend>)"
        ),
    )
    p.add_argument(
        "--distill-from",
        type=Path,
        default=None,
        metavar="RUN_DIR",
        help=(
            "start a new pixel run (--inputs vision+proprio or vision) from RUN_DIR, a run trained with "
            "--inputs state: its manager is carried over and each worker of its sequence is "
            "distilled into the paper's pixel network by DAgger (see agents/distill.py); with "
            "--init-from PIXEL_RUN (an earlier distilled run), its workers are the starting students "
            "and DAgger goes on from them"
        ),
    )
    p.add_argument("--distill-rounds", type=int, default=5, help="DAgger rounds per worker (with --distill-from)")
    p.add_argument(
        "--distill-steps", type=int, default=2048, help="env steps labelled per DAgger round (with --distill-from)"
    )
    p.add_argument(
        "--distill-processes",
        type=int,
        default=1,
        help="macro-steps distilled at once, one process each (with --distill-from; 2 uses both cores here)",
    )
    p.add_argument(
        "--distill-own-starts",
        type=int,
        default=0,
        metavar="EPISODES",
        help=(
            "with --distill-from and --init-from: run the earlier students' sequence on EPISODES fresh layouts and "
            "add the states they reach at each node to the teacher's start states there"
        ),
    )
    p.add_argument("--config", type=Path, default=None, help="JSON file of HRLConfig overrides")
    p.add_argument("--iterations", type=int, default=None, help="manager decisions (overrides the profile)")
    p.add_argument("--checkpoint-every", type=int, default=1, help="manager decisions between checkpoints")
    p.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest on 2 shared cores)")
    p.add_argument("--no-eval", action="store_true", help="skip the evaluation at the end")
    p.add_argument(
        "--stop-at-goal",
        action="store_true",
        help="end the manager's decisions at the first one that brings the target home (then --polish, if given)",
    )
    p.add_argument(
        "--polish",
        type=int,
        default=0,
        metavar="ROUNDS",
        help=(
            "after the decisions, follow the plan through the discovered transitions ROUNDS times, "
            "training the workers that fail along it (forced decisions, logged like the others)"
        ),
    )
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


def _explicit(args: argparse.Namespace) -> dict[str, Any]:
    """The `SETTINGS` passed on the command line (flags left at None are not)."""
    return {k: getattr(args, k) for k in SETTINGS if getattr(args, k) is not None}


def _setting(args: argparse.Namespace, name: str) -> Any:
    value = getattr(args, name)
    return DEFAULTS[name] if value is None else value


def _default_out(args: argparse.Namespace) -> Path:
    inputs = _setting(args, "inputs").replace("+", "_")
    return Path("runs") / f"{_setting(args, 'profile')}-{inputs}-s{_setting(args, 'seed')}"


def _config_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The JSON object of --config (empty without it); exit 2 if it is missing or not valid JSON."""
    if args.config is None:
        return {}
    if not args.config.is_file():
        _fail(f"--config {args.config} does not exist")
    try:
        overrides = json.loads(args.config.read_text())
    except json.JSONDecodeError as exc:
        _fail(f"--config {args.config} is not valid JSON: {exc}")
    if not isinstance(overrides, dict):
        _fail(f"--config {args.config} must hold a JSON object of HRLConfig fields, not {type(overrides).__name__}")
    return overrides


def _flag_overrides(args: argparse.Namespace, settings: dict[str, Any]) -> dict[str, Any]:
    out = {**settings, "torch_threads": args.threads}
    if args.iterations is not None:
        out["iterations"] = args.iterations
    return out


def _resolve_config(args: argparse.Namespace) -> Any:
    """A new run's `HRLConfig`: the profile, then --config, then the flags (defaults filled in)."""
    from flatland_tools.agents.hrl import profile_config

    settings = {k: _setting(args, k) for k in SETTINGS}
    try:
        return profile_config(_setting(args, "profile"), **_config_overrides(args), **_flag_overrides(args, settings))
    except (TypeError, ValueError) as exc:
        _fail(str(exc))


def _check_flags(args: argparse.Namespace) -> None:
    """Exit 2 on flag combinations that make no sense, before anything is read or written."""
    if args.distill_from is not None and (args.resume or args.baseline is not None):
        _fail("--distill-from starts a new run; it cannot be combined with --resume or --baseline")
    if args.init_from is not None and args.resume:
        _fail(
            "--init-from starts a new run and --resume continues one; pass one of them "
            "(to continue a fine-tuned run, use --resume --out RUN_DIR)"
        )
    if args.init_from is not None and args.baseline is not None:
        _fail("--init-from starts from a hierarchical run; it cannot be combined with --baseline")
    if args.distill_from is not None and args.inputs == "state":
        _fail("--distill-from distils into pixel workers: pass --inputs vision+proprio or --inputs vision")
    if args.distill_own_starts and args.init_from is None:
        _fail("--distill-own-starts runs an earlier distilled run's workers: pass it with --init-from PIXEL_RUN")
    if args.distill_rounds < 1 or args.distill_steps < 8 or args.distill_processes < 1 or args.distill_own_starts < 0:
        _fail(
            "--distill-rounds and --distill-processes must be at least 1, --distill-steps at least 8 "
            "and --distill-own-starts at least 0"
        )


def train_main(argv: list[str] | None = None) -> None:
    """``flatland-train``: see ``--help``."""
    args = _train_parser().parse_args(argv)
    _check_flags(args)
    import torch

    from flatland_tools import runs

    torch.set_num_threads(max(1, args.threads))
    if args.baseline == "flat":
        _train_flat(args, args.out or _default_out(args), runs)
        return
    if args.distill_from is not None:
        trainer, out = _distill_from(args, runs)
    elif args.resume:
        trainer, out = _resume(args, runs)
    elif args.init_from is not None:
        trainer, out = _init_from(args, runs)
    else:
        trainer, out = _new_run(args, runs)
    _run_training(trainer, trainer.config, out, args, runs)
    if not args.no_eval:
        _evaluate_and_report(trainer, out, runs)


def _new_run(args: argparse.Namespace, runs: Any) -> tuple[Any, Path]:
    from flatland_tools.agents.hrl import HRLTrainer

    out: Path = args.out or _default_out(args)
    if (out / runs.CHECKPOINT).exists():
        _fail(f"{out} already holds a run; pass --resume to continue it or choose another --out")
    config = _resolve_config(args)
    trainer = HRLTrainer(config)
    out.mkdir(parents=True, exist_ok=True)
    runs.write_json(out / runs.CONFIG, config.to_dict())
    return trainer, out


def _resume(args: argparse.Namespace, runs: Any) -> tuple[Any, Path]:
    """The trainer of the run in --out, at its last checkpoint; exit 2 if an explicit --backend,
    --inputs, --scene or --seed differs from the checkpoint's."""
    from flatland_tools.agents.checkpoint import load_trainer

    out: Path = args.out or _default_out(args)
    try:
        state = runs.load_checkpoint(out)
    except runs.RunDirError as exc:
        _fail(f"cannot resume: {exc}")
    trained = state.get("config", {})
    wrong = {k: v for k, v in _explicit(args).items() if k in trained and trained[k] != v}
    if wrong:
        was = ", ".join(f"{k}={trained[k]}" for k in wrong)
        asked = ", ".join(f"--{k} {v}" for k, v in wrong.items())
        _fail(
            f"cannot resume: the checkpoint in {out} was trained with {was} but {asked} was passed; drop the "
            "flag(s) to resume, or start a new run (on another backend: --init-from)"
        )
    try:
        trainer = load_trainer(state, f"checkpoint {out / runs.CHECKPOINT}")
    except (ValueError, KeyError, TypeError) as exc:
        _fail(f"cannot resume: {exc}")
    trainer.config.torch_threads = args.threads
    if args.iterations is not None:
        trainer.config.iterations = args.iterations
    return trainer, out


def _init_from(args: argparse.Namespace, runs: Any) -> tuple[Any, Path]:
    """A new run's trainer started from --init-from's checkpoint (see `init_trainer_from`); exit 2,
    with nothing written, if the source is missing, corrupt, not hierarchical, or does not fit."""
    from flatland_tools.agents.checkpoint import HRL_FORMAT, init_trainer_from, merge_config, shape_mismatch

    source: Path = args.init_from
    if not source.is_dir():
        _fail(f"--init-from {source} does not exist (pass a flatland-train run directory)")
    try:
        state = runs.load_checkpoint(source)
    except runs.RunDirError as exc:
        _fail(f"--init-from {source}: {exc}")
    if state.get("format") != HRL_FORMAT or not isinstance(state.get("config"), dict):
        _fail(f"--init-from {source} holds a {state.get('format')!r} checkpoint, not a hierarchical ({HRL_FORMAT}) one")
    trained = state["config"]
    explicit = _explicit(args)
    wrong = shape_mismatch(trained, explicit)
    if wrong:
        was = ", ".join(f"{k}={trained.get(k)}" for k in wrong)
        asked = ", ".join(f"--{k} {explicit[k]}" for k in wrong)
        _fail(
            f"--init-from {source} was trained with {was} but {asked} was passed: the worker networks' input "
            "shapes depend on the scene and inputs, so drop the flag(s) or pass the source run's value"
        )
    config = _fine_tune_config(args, trained, explicit, merge_config)
    out: Path = args.out or Path("runs") / f"{source.name}-ft-{config.backend}"
    if (out / runs.CHECKPOINT).exists():
        _fail(f"{out} already holds a run; choose another --out (or --resume it without --init-from)")
    try:
        trainer = init_trainer_from(state, config, f"checkpoint {source / runs.CHECKPOINT}")
    except (ValueError, KeyError, TypeError) as exc:
        _fail(f"cannot start from {source}: {exc}")
    out.mkdir(parents=True, exist_ok=True)
    runs.write_json(out / runs.CONFIG, {**config.to_dict(), "init_from": str(source)})
    return trainer, out


def _distill_from(args: argparse.Namespace, runs: Any) -> tuple[Any, Path]:
    """A pixel-input trainer distilled from --distill-from's state-input run, saved in --out."""
    from flatland_tools.agents.checkpoint import trainer_state_dict
    from flatland_tools.agents.distill import DistillConfig, distill_trainer

    source: Path = args.distill_from
    teacher = _load_run_trainer(source, "--distill-from", "a flatland-train run directory", runs)
    if teacher.config.inputs != "state":
        _fail(
            f"--distill-from {source} was trained with inputs={teacher.config.inputs}; the teacher needs inputs=state"
        )
    inputs = args.inputs or "vision+proprio"
    out: Path = args.out or Path("runs") / f"{source.name}-distilled-{inputs.replace('+', '_')}"
    if (out / runs.CHECKPOINT).exists():
        _fail(f"{out} already holds a run; choose another --out")
    teacher.config.torch_threads = args.threads
    students = _distill_students(args, runs, inputs)
    dcfg = DistillConfig(
        rounds=args.distill_rounds,
        steps_per_round=args.distill_steps,
        seed=teacher.config.seed,
        processes=args.distill_processes,
        own_episodes=args.distill_own_starts,
    )
    start = time.perf_counter()
    try:
        trainer, report = distill_trainer(teacher, inputs, dcfg, students=students)
    except ValueError as exc:
        _fail(f"--distill-from {source}: {exc}")
    trainer.config.iterations = trainer.iteration  # nothing left for the manager loop to do
    out.mkdir(parents=True, exist_ok=True)
    origin = {"distill_from": str(source)}
    if args.init_from is not None:
        origin["init_from"] = str(args.init_from)
    runs.write_json(out / runs.CONFIG, {**trainer.config.to_dict(), **origin})
    runs.write_json(out / "distill.json", {**report, "wall_s": round(time.perf_counter() - start, 2)})
    runs.save_checkpoint(out, trainer_state_dict(trainer))
    return trainer, out


def _load_run_trainer(source: Path, flag: str, expected: str, runs: Any) -> Any:
    """The `HRLTrainer` saved in run directory `source` (passed as `flag`), or exit 2 naming it."""
    from flatland_tools.agents.checkpoint import load_trainer

    if not source.is_dir():
        _fail(f"{flag} {source} does not exist (pass {expected})")
    try:
        return load_trainer(runs.load_checkpoint(source), f"checkpoint {source / runs.CHECKPOINT}")
    except (runs.RunDirError, ValueError, KeyError, TypeError) as exc:
        _fail(f"{flag} {source}: {exc}")


def _distill_students(args: argparse.Namespace, runs: Any, inputs: str) -> Any:
    """The earlier distilled run (--init-from with --distill-from) whose workers DAgger goes on from, or None."""
    source: Path | None = args.init_from
    if source is None:
        return None
    students = _load_run_trainer(source, "--init-from", "an earlier --distill-from run directory", runs)
    if students.config.inputs != inputs:
        _fail(
            f"--init-from {source} was trained with inputs={students.config.inputs} but --inputs {inputs} was "
            "passed: continue a distilled run with its own --inputs"
        )
    return students


def _fine_tune_config(args: argparse.Namespace, trained: dict[str, Any], explicit: dict[str, Any], merge: Any) -> Any:
    """The source run's config, then --profile (if given), --config, and the explicit flags."""
    from flatland_tools.agents.hrl import PROFILES as PROFILE_FIELDS

    profile = PROFILE_FIELDS[args.profile] if args.profile is not None else {}
    try:
        return merge(trained, profile, _config_overrides(args), _flag_overrides(args, explicit))
    except (TypeError, ValueError) as exc:
        _fail(f"cannot configure the run from --init-from {args.init_from}: {exc}")


def _train_flat(args: argparse.Namespace, out: Path, runs: Any) -> None:
    from flatland_tools.agents.flat import flat_checkpoint, train_flat

    if args.resume:
        _fail("--resume is for hierarchical runs; a flat baseline trains in one go")
    if (out / "flat_summary.json").exists() or (out / runs.CHECKPOINT).exists():
        _fail(f"{out} already holds a run; choose another --out")
    config = _resolve_config(args)
    out.mkdir(parents=True, exist_ok=True)
    runs.write_json(out / runs.CONFIG, {**config.to_dict(), "baseline": "flat"})
    result = train_flat(config)
    runs.save_checkpoint(out, flat_checkpoint(config, result.pop("net")))
    runs.write_json(out / "flat_summary.json", result)
    print(json.dumps(result, indent=2))


def _wall_so_far(out: Path, runs: Any) -> float:
    """Seconds a resumed run had trained: its last kept metrics row (a killed run has no summary yet)."""
    rows = runs.read_metrics(out)
    last = float(rows[-1]["wall_s"]) if rows else 0.0
    done = float(runs.read_json(out / runs.SUMMARY)["wall_s"]) if (out / runs.SUMMARY).exists() else 0.0
    return max(last, done)


def _run_training(trainer: Any, config: Any, out: Path, args: Any, runs: Any) -> None:
    from tqdm import tqdm

    from flatland_tools.agents.checkpoint import trainer_state_dict as state_dict

    log = runs.MetricsLog(out)
    if args.resume:
        log.truncate_after(trainer.iteration)
    start = time.perf_counter()
    wall_before = _wall_so_far(out, runs) if args.resume else 0.0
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


def _evaluate_and_report(trainer: Any, out: Path, runs: Any) -> None:
    from flatland_tools.agents.evaluate import LearnedWorker, evaluate_sequence

    sequence = trainer.sequence()
    worker = LearnedWorker(trainer.workers, trainer.config.frame_stack, trainer.worker_key)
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
