"""Where a ``flatland-train`` run's trainer comes from: a new run, ``--resume``, ``--init-from``,
``--distill-from``, or the flat baseline (``--baseline flat``). Each exits 2, with nothing written,
on a missing or corrupt source or flags that contradict it."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from flatland_tools.cli.common import (
    config_overrides,
    default_out,
    explicit_settings,
    fail,
    flag_overrides,
    resolve_config,
)


def new_run(args: argparse.Namespace, runs: Any) -> tuple[Any, Path]:
    from flatland_tools.agents.hrl import HRLTrainer

    out: Path = args.out or default_out(args)
    if (out / runs.CHECKPOINT).exists():
        fail(f"{out} already holds a run; pass --resume to continue it or choose another --out")
    config = resolve_config(args)
    trainer = HRLTrainer(config)
    out.mkdir(parents=True, exist_ok=True)
    runs.write_json(out / runs.CONFIG, config.to_dict())
    return trainer, out


def resume_run(args: argparse.Namespace, runs: Any) -> tuple[Any, Path]:
    """The trainer of the run in --out, at its last checkpoint; exit 2 if an explicit --backend,
    --inputs, --scene or --seed differs from the checkpoint's."""
    from flatland_tools.agents.checkpoint import load_trainer

    out: Path = args.out or default_out(args)
    try:
        state = runs.load_checkpoint(out)
    except runs.RunDirError as exc:
        fail(f"cannot resume: {exc}")
    trained = state.get("config", {})
    wrong = {k: v for k, v in explicit_settings(args).items() if k in trained and trained[k] != v}
    if wrong:
        was = ", ".join(f"{k}={trained[k]}" for k in wrong)
        asked = ", ".join(f"--{k} {v}" for k, v in wrong.items())
        fail(
            f"cannot resume: the checkpoint in {out} was trained with {was} but {asked} was passed; drop the "
            "flag(s) to resume, or start a new run (on another backend: --init-from)"
        )
    try:
        trainer = load_trainer(state, f"checkpoint {out / runs.CHECKPOINT}")
    except (ValueError, KeyError, TypeError) as exc:
        fail(f"cannot resume: {exc}")
    apply_resume_config(args, trainer, out, runs)
    trainer.config.torch_threads = args.threads
    if args.iterations is not None:
        trainer.config.iterations = args.iterations
    return trainer, out


FIXED_ON_RESUME = ("scene", "inputs", "backend", "seed", "ddqn")
"""HRLConfig fields a resumed run keeps: its networks, world, seeds and built manager depend on them."""


def apply_resume_config(args: argparse.Namespace, trainer: Any, out: Path, runs: Any) -> None:
    """With --resume --config FILE: merge FILE's fields into the resumed run's config (e.g. polish
    settings), recorded in its ``config.json`` under ``resumed_with``; exit 2 if FILE changes a
    `FIXED_ON_RESUME` field or names an unknown one."""
    from flatland_tools.agents.checkpoint import merge_config, trainer_state_dict
    from flatland_tools.agents.flat import RUN_ONLY_KEYS

    overrides = config_overrides(args)
    if not overrides:
        return
    current = trainer.config.to_dict()
    fixed = [
        k for k in FIXED_ON_RESUME if k in overrides and merge_config(current, {k: overrides[k]}).to_dict() != current
    ]
    if fixed:
        fail(
            f"--config {args.config} changes {', '.join(fixed)}, which a resumed run keeps (its networks, world, "
            "seeds and manager depend on them); drop those fields, or start a new run (--init-from to carry it over)"
        )
    try:
        trainer.config = merge_config(current, overrides)
    except (TypeError, ValueError) as exc:
        fail(f"--config {args.config}: {exc}")
    recorded = runs.read_json(out / runs.CONFIG) if (out / runs.CONFIG).is_file() else {}
    history = [*recorded.get("resumed_with", []), {"config": str(args.config), "fields": overrides}]
    # the checkpoint and config.json agree from here on, even if the run stops before a decision
    runs.save_checkpoint(out, trainer_state_dict(trainer))
    origin = {k: v for k, v in recorded.items() if k in RUN_ONLY_KEYS}  # where the run came from
    runs.write_json(out / runs.CONFIG, {**trainer.config.to_dict(), **origin, "resumed_with": history})


def init_from_run(args: argparse.Namespace, runs: Any) -> tuple[Any, Path]:
    """A new run's trainer started from --init-from's checkpoint (see `init_trainer_from`); exit 2,
    with nothing written, if the source is missing, corrupt, not hierarchical, or does not fit."""
    from flatland_tools.agents.checkpoint import HRL_FORMAT, init_trainer_from, merge_config, shape_mismatch

    source: Path = args.init_from
    if not source.is_dir():
        fail(f"--init-from {source} does not exist (pass a flatland-train run directory)")
    try:
        state = runs.load_checkpoint(source)
    except runs.RunDirError as exc:
        fail(f"--init-from {source}: {exc}")
    if state.get("format") != HRL_FORMAT or not isinstance(state.get("config"), dict):
        fail(f"--init-from {source} holds a {state.get('format')!r} checkpoint, not a hierarchical ({HRL_FORMAT}) one")
    trained = state["config"]
    explicit = explicit_settings(args)
    wrong = shape_mismatch(trained, explicit)
    if wrong:
        was = ", ".join(f"{k}={trained.get(k)}" for k in wrong)
        asked = ", ".join(f"--{k} {explicit[k]}" for k in wrong)
        fail(
            f"--init-from {source} was trained with {was} but {asked} was passed: the worker networks' input "
            "shapes depend on the scene and inputs, so drop the flag(s) or pass the source run's value"
        )
    config = fine_tune_config(args, trained, explicit, merge_config)
    out: Path = args.out or Path("runs") / f"{source.name}-ft-{config.backend}"
    if (out / runs.CHECKPOINT).exists():
        fail(f"{out} already holds a run; choose another --out (or --resume it without --init-from)")
    try:
        trainer = init_trainer_from(state, config, f"checkpoint {source / runs.CHECKPOINT}")
    except (ValueError, KeyError, TypeError) as exc:
        fail(f"cannot start from {source}: {exc}")
    out.mkdir(parents=True, exist_ok=True)
    runs.write_json(out / runs.CONFIG, {**config.to_dict(), "init_from": str(source)})
    return trainer, out


def distill_from_run(args: argparse.Namespace, runs: Any) -> tuple[Any, Path]:
    """A pixel-input trainer distilled from --distill-from's state-input run, saved in --out."""
    from flatland_tools.agents.checkpoint import trainer_state_dict
    from flatland_tools.agents.distill import DistillConfig, distill_trainer

    source: Path = args.distill_from
    teacher = load_run_trainer(source, "--distill-from", "a flatland-train run directory", runs)
    if teacher.config.inputs != "state":
        fail(f"--distill-from {source} was trained with inputs={teacher.config.inputs}; the teacher needs inputs=state")
    inputs = args.inputs or "vision+proprio"
    out: Path = args.out or Path("runs") / f"{source.name}-distilled-{inputs.replace('+', '_')}"
    if (out / runs.CHECKPOINT).exists():
        fail(f"{out} already holds a run; choose another --out")
    teacher.config.torch_threads = args.threads
    students = distill_students(args, runs, inputs)
    dcfg = DistillConfig(
        rounds=args.distill_rounds,
        steps_per_round=args.distill_steps,
        seed=teacher.config.seed,
        processes=args.distill_processes,
        own_episodes=args.distill_own_starts,
        final_epochs=args.distill_final_epochs,
        buffer_size=args.distill_buffer,
    )
    start = time.perf_counter()
    try:
        trainer, report = distill_trainer(teacher, inputs, dcfg, students=students)
    except ValueError as exc:
        fail(f"--distill-from {source}: {exc}")
    trainer.config.iterations = trainer.iteration  # nothing left for the manager loop to do
    out.mkdir(parents=True, exist_ok=True)
    origin = {"distill_from": str(source)}
    if args.init_from is not None:
        origin["init_from"] = str(args.init_from)
    runs.write_json(out / runs.CONFIG, {**trainer.config.to_dict(), **origin})
    runs.write_json(out / "distill.json", {**report, "wall_s": round(time.perf_counter() - start, 2)})
    runs.save_checkpoint(out, trainer_state_dict(trainer))
    return trainer, out


def load_run_trainer(source: Path, flag: str, expected: str, runs: Any) -> Any:
    """The `HRLTrainer` saved in run directory `source` (passed as `flag`), or exit 2 naming it."""
    from flatland_tools.agents.checkpoint import load_trainer

    if not source.is_dir():
        fail(f"{flag} {source} does not exist (pass {expected})")
    try:
        return load_trainer(runs.load_checkpoint(source), f"checkpoint {source / runs.CHECKPOINT}")
    except (runs.RunDirError, ValueError, KeyError, TypeError) as exc:
        fail(f"{flag} {source}: {exc}")


def distill_students(args: argparse.Namespace, runs: Any, inputs: str) -> Any:
    """The earlier distilled run (--init-from with --distill-from) whose workers DAgger goes on from, or None."""
    source: Path | None = args.init_from
    if source is None:
        return None
    students = load_run_trainer(source, "--init-from", "an earlier --distill-from run directory", runs)
    if students.config.inputs != inputs:
        fail(
            f"--init-from {source} was trained with inputs={students.config.inputs} but --inputs {inputs} was "
            "passed: continue a distilled run with its own --inputs"
        )
    return students


def fine_tune_config(args: argparse.Namespace, trained: dict[str, Any], explicit: dict[str, Any], merge: Any) -> Any:
    """The source run's config, then --profile (if given), --config, and the explicit flags."""
    from flatland_tools.agents.hrl import PROFILES as PROFILE_FIELDS

    profile = PROFILE_FIELDS[args.profile] if args.profile is not None else {}
    try:
        return merge(trained, profile, config_overrides(args), flag_overrides(args, explicit))
    except (TypeError, ValueError) as exc:
        fail(f"cannot configure the run from --init-from {args.init_from}: {exc}")


def train_flat_baseline(args: argparse.Namespace, out: Path, runs: Any) -> None:
    from flatland_tools.agents.flat import flat_checkpoint, train_flat

    if args.resume:
        fail("--resume is for hierarchical runs; a flat baseline trains in one go")
    if (out / "flat_summary.json").exists() or (out / runs.CHECKPOINT).exists():
        fail(f"{out} already holds a run; choose another --out")
    config = resolve_config(args)
    out.mkdir(parents=True, exist_ok=True)
    runs.write_json(out / runs.CONFIG, {**config.to_dict(), "baseline": "flat"})
    result = train_flat(config)
    runs.save_checkpoint(out, flat_checkpoint(config, result.pop("net")))
    runs.write_json(out / "flat_summary.json", result)
    print(json.dumps(result, indent=2))
