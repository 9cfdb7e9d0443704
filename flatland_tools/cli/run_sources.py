"""Where a ``flatland-train`` run's hierarchy comes from: a new run, ``--resume``, ``--init-from``,
or the flat baseline (``--baseline flat``). Each exits 2, with nothing written, on a missing or
corrupt source, a bad config, or flags that contradict the run."""

from __future__ import annotations

import argparse
import atexit
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from flatland_tools.cli.common import (
    check_device,
    check_scene,
    config_overrides,
    default_out,
    explicit_settings,
    fail,
    flag_overrides,
    resolve_config,
)

if TYPE_CHECKING:
    from flatland_tools.agents.config import HRLConfig
    from flatland_tools.agents.hierarchy.stage_log import StageLog
    from flatland_tools.agents.hierarchy.trainer import HRLTrainer
    from flatland_tools.runs import RunLock

T = TypeVar("T")

FIXED_ON_RESUME = ("scene", "inputs", "backend", "seed", "ddqn")
"""Config fields a resumed run keeps: its networks, world, seeds and built manager depend on them."""


HELD_LOCKS: list[RunLock] = []
"""The run-directory locks this process holds (`release_locks` at the end of a command)."""


def take_lock(out: Path) -> None:
    """Become the one writer of `out` until `release_locks` (`runs.RunLock`), or exit 2."""
    from flatland_tools import runs

    try:
        lock = runs.RunLock(out).acquire()
    except runs.RunLockedError as exc:
        fail(str(exc))
    HELD_LOCKS.append(lock)
    atexit.register(lock.release)


def release_locks() -> None:
    while HELD_LOCKS:
        HELD_LOCKS.pop().release()


def start_run_dir(out: Path, config: HRLConfig, **origin: str) -> None:
    """Create `out` as this process's run directory: the lock, the scene's own copy, ``config.json``."""
    from flatland_tools import runs

    out.mkdir(parents=True, exist_ok=True)
    take_lock(out)
    _refuse_existing(out)  # a trainer that started on the same --out a moment ago
    digest = runs.store_scene(out, config.scene)
    runs.write_json(out / runs.CONFIG, {**config.to_dict(), **origin, "scene_sha256": digest})
    if not origin.get("baseline"):
        from flatland_tools.agents.hierarchy.stage_log import StageLog

        StageLog().write(out)  # resumable from here on, even if killed during its first decision


def _refuse_existing(out: Path) -> None:
    from flatland_tools import runs

    if (out / "stage.json").exists() or (out / runs.CHECKPOINT).exists() or (out / runs.CONFIG).exists():
        fail(f"{out} already holds a run; pass --resume to continue it or choose another --out")


def new_run(args: argparse.Namespace) -> tuple[HRLConfig, HRLTrainer, Path]:
    """(run config, hierarchy trainer, run directory) of a new run; the directory is created only
    after the config, the scene and the trainer were built."""
    from flatland_tools.agents.hierarchy.pipeline import hierarchy_config
    from flatland_tools.agents.hierarchy.trainer import HRLTrainer

    config = resolve_config(args)
    check_scene(config.scene)
    check_device(config)
    out: Path = args.out or default_out(args, config)
    _refuse_existing(out)
    trainer = _build(HRLTrainer, hierarchy_config(config))
    teacher = reused_teacher(config) if config.pipeline.teacher_from else None
    start_run_dir(out, config)
    if teacher is not None:
        trainer = adopt_teacher(out, config, teacher)
    return config, trainer, out


TEACHER_STAGES = ("discover", "polish", "practice")


def reused_teacher(config: HRLConfig) -> tuple[Path, StageLog, str]:
    """(source run, its stage log, its teacher checkpoint name) of ``pipeline.teacher_from``; exit 2
    unless that run finished its teacher's stages with this run's seed and hierarchy settings
    (`PIXEL_ONLY_FIELDS` may differ when the teacher has state inputs)."""
    from flatland_tools import runs
    from flatland_tools.agents.config import PIXEL_ONLY_FIELDS
    from flatland_tools.agents.hierarchy.pipeline import TEACHER, hierarchy_config
    from flatland_tools.agents.hierarchy.stage_log import StageLog

    source = Path(config.pipeline.teacher_from)
    if not (source / "stage.json").is_file():
        fail(f"pipeline.teacher_from {source} is not a flatland-train run directory (no stage.json)")
    try:
        stages = StageLog.read(source)
    except runs.RunDirError as exc:
        fail(f"pipeline.teacher_from {source}: {exc}")
    if not all(s in stages.finished for s in TEACHER_STAGES):
        fail(f"pipeline.teacher_from {source} has not finished its teacher's stages {list(TEACHER_STAGES)}")
    theirs, ours = hierarchy_config(run_config(source)).to_dict(), hierarchy_config(config).to_dict()
    ignored = {"pipeline", "inputs", "device"} | (PIXEL_ONLY_FIELDS if ours["inputs"] == "state" else set())
    differ = sorted(k for k in ours if k not in ignored and ours[k] != theirs.get(k))
    if differ:
        fail(f"pipeline.teacher_from {source} was trained with other settings: {', '.join(differ)}")
    name = TEACHER if (source / TEACHER).is_file() else runs.CHECKPOINT
    return source, stages, name


def adopt_teacher(out: Path, config: HRLConfig, teacher: tuple[Path, StageLog, str]) -> HRLTrainer:
    """Start run `out` at distillation with the teacher of `teacher` (see `reused_teacher`)."""
    from flatland_tools import runs
    from flatland_tools.agents.config import PIXEL_ONLY_FIELDS
    from flatland_tools.agents.hierarchy.checkpoint import load_trainer
    from flatland_tools.agents.hierarchy.stage_log import StageLog

    source, stages, name = teacher
    state = runs.load_checkpoint(source, name)
    runs.name_recorded_scene(state, config.scene)
    state["config"].update({k: getattr(config, k) for k in PIXEL_ONLY_FIELDS})  # this run's, for its students
    runs.save_checkpoint(out, state)
    if (source / runs.METRICS).is_file():
        runs.atomic_write_bytes(out / runs.METRICS, (source / runs.METRICS).read_bytes())
    log = StageLog(
        stage="distill" if config.inputs != "state" else "evaluate",
        finished={s: {**stages.finished[s], "reused_from": str(source)} for s in TEACHER_STAGES},
        wall_s={s: stages.wall_s.get(s, 0.0) for s in TEACHER_STAGES},
    )
    log.write(out)
    return load_trainer(state, f"checkpoint {out / runs.CHECKPOINT}")


def _build(make: Callable[..., T], *args: object) -> T:
    try:
        return make(*args)
    except (ValueError, TypeError, KeyError) as exc:
        fail(f"cannot build the run: {exc}")


def run_config(out: Path) -> HRLConfig:
    """The `HRLConfig` recorded in ``out/config.json``; exit 2 if it is missing or damaged."""
    from flatland_tools import runs
    from flatland_tools.agents.config import HRLConfig
    from flatland_tools.agents.flat import RUN_ONLY_KEYS

    try:
        recorded = runs.read_json(out / runs.CONFIG)
        if not isinstance(recorded, dict):
            raise ValueError("it does not hold a JSON object")
        return HRLConfig.from_dict({k: v for k, v in recorded.items() if k not in RUN_ONLY_KEYS})
    except (runs.RunDirError, ValueError, TypeError) as exc:
        fail(f"cannot resume {out}: {out / runs.CONFIG} is damaged ({exc}); start a new run")


def resume_run(args: argparse.Namespace) -> tuple[HRLConfig, HRLTrainer, Path]:
    """(run config, trainer at the stage in progress, run directory) of the run in --out; exit 2 if
    an explicit --backend, --inputs, --scene or --seed differs from the run's."""
    from flatland_tools import runs
    from flatland_tools.agents.flat import RUN_ONLY_KEYS
    from flatland_tools.agents.hierarchy.checkpoint import merge_config

    out: Path = args.out or default_out(args)
    if not (out / "stage.json").is_file():
        fail(f"cannot resume: {out} holds no pipeline run (no stage.json); start one without --resume")
    take_lock(out)
    config = run_config(out)
    from flatland_tools.agents.hierarchy.stage_log import StageLog

    try:
        StageLog.read(out)
    except runs.RunDirError as exc:
        fail(f"cannot resume: {exc}; start a new run")
    wrong = {k: v for k, v in explicit_settings(args).items() if getattr(config, k) != v}
    if wrong:
        was = ", ".join(f"{k}={getattr(config, k)}" for k in wrong)
        asked = ", ".join(f"--{k} {v}" for k, v in wrong.items())
        fail(f"cannot resume: {out} was trained with {was} but {asked} was passed; drop the flag(s) to resume")
    overrides = {**config_overrides(args), **flag_overrides(args, {})}
    if overrides:
        config = _merged(args, config, overrides, merge_config)
    check_device(config)  # before config.json records a device this machine lacks
    if overrides:
        recorded = runs.read_json(out / runs.CONFIG)
        history = [*recorded.get("resumed_with", []), {"config": str(args.config), "fields": overrides}]
        origin = {k: v for k, v in recorded.items() if k in RUN_ONLY_KEYS and k != "resumed_with"}
        runs.write_json(out / runs.CONFIG, {**config.to_dict(), **origin, "resumed_with": history})
    trainer = _resumed_trainer(out, config)
    if overrides:
        from flatland_tools.agents.hierarchy.checkpoint import trainer_state_dict

        trainer.config = merge_config(trainer.config.to_dict(), overrides)
        runs.save_checkpoint(out, trainer_state_dict(trainer))  # the checkpoint and config.json agree from here on
    scene = runs.run_scene(out, config.scene, warn=lambda m: print(m, file=sys.stderr))
    config.scene = trainer.config.scene = scene
    return config, trainer, out


def _resumed_trainer(out: Path, config: HRLConfig) -> HRLTrainer:
    """The trainer at `out`'s last checkpoint, or a new one if the run stopped before its first."""
    from flatland_tools import runs
    from flatland_tools.agents.hierarchy.checkpoint import load_trainer
    from flatland_tools.agents.hierarchy.pipeline import hierarchy_config
    from flatland_tools.agents.hierarchy.stage_log import StageLog
    from flatland_tools.agents.hierarchy.trainer import HRLTrainer

    if not (out / runs.CHECKPOINT).is_file() and StageLog.read(out).stage == "discover":
        return _build(HRLTrainer, hierarchy_config(config))  # killed during its first decision
    try:
        state = runs.load_checkpoint(out)
        runs.name_recorded_scene(state, config.scene)
        return load_trainer(state, f"checkpoint {out / runs.CHECKPOINT}", device=config.device)
    except (runs.RunDirError, ValueError, KeyError, TypeError) as exc:
        fail(f"cannot resume: {exc}")


def _merged(
    args: argparse.Namespace, config: HRLConfig, overrides: dict[str, Any], merge: Callable[..., HRLConfig]
) -> HRLConfig:
    """`config` with `overrides` merged in; exit 2 if they change a `FIXED_ON_RESUME` field."""
    current = config.to_dict()
    try:
        fixed = [
            k for k in FIXED_ON_RESUME if k in overrides and merge(current, {k: overrides[k]}).to_dict() != current
        ]
        if fixed:
            fail(
                f"--config {args.config} changes {', '.join(fixed)}, which a resumed run keeps (its networks, world, "
                "seeds and manager depend on them); drop those fields, or start a new run"
            )
        return merge(current, overrides)
    except (TypeError, ValueError) as exc:
        fail(f"--config {args.config}: {exc}")


def init_from_run(args: argparse.Namespace) -> tuple[HRLConfig, HRLTrainer, Path]:
    """A new run whose hierarchy starts from --init-from's (see `init_trainer_from`): the source run's
    config with this command's --profile, --config and flags applied."""
    from flatland_tools import runs
    from flatland_tools.agents.hierarchy.checkpoint import HRL_FORMAT, init_trainer_from, merge_config
    from flatland_tools.agents.hierarchy.pipeline import TEACHER, hierarchy_config
    from flatland_tools.agents.hierarchy.trainer import PROFILES

    source: Path = args.init_from
    if not source.is_dir():
        fail(f"--init-from {source} does not exist (pass a flatland-train run directory)")
    name = TEACHER if (source / TEACHER).is_file() else runs.CHECKPOINT
    try:
        state = runs.load_checkpoint(source, name)
    except runs.RunDirError as exc:
        fail(f"--init-from {source}: {exc}")
    if state.get("format") != HRL_FORMAT or not isinstance(state.get("config"), dict):
        fail(f"--init-from {source} holds a {state.get('format')!r} checkpoint, not a hierarchical ({HRL_FORMAT}) one")
    base = run_config(source).to_dict() if (source / runs.CONFIG).is_file() else state["config"]
    runs.name_recorded_scene(state, base["scene"])
    profile = PROFILES[args.profile] if args.profile is not None else {}
    try:
        config = merge_config(base, profile, config_overrides(args), flag_overrides(args, explicit_settings(args)))
    except (TypeError, ValueError) as exc:
        fail(f"cannot configure the run from --init-from {source}: {exc}")
    if hierarchy_config(config).inputs != state["config"].get("inputs"):
        fail(
            f"--init-from {source}'s hierarchy was trained with inputs={state['config'].get('inputs')}, which "
            f"this run's hierarchy (inputs={hierarchy_config(config).inputs}) cannot start from"
        )
    check_scene(config.scene)
    check_device(config)
    out: Path = args.out or Path("runs") / f"{source.name}-ft-{config.backend}"
    _refuse_existing(out)
    try:
        trainer = init_trainer_from(state, hierarchy_config(config), f"checkpoint {source / name}")
    except (ValueError, KeyError, TypeError) as exc:
        fail(f"cannot start from {source}: {exc}")
    start_run_dir(out, config, init_from=str(source))
    return config, trainer, out


def train_flat_baseline(args: argparse.Namespace) -> None:
    """The flat PPO baseline with --budget env steps (default: the profile's hierarchy budget)."""
    from flatland_tools import runs
    from flatland_tools.agents.flat import flat_checkpoint, train_flat

    config = resolve_config(args)
    check_scene(config.scene)
    check_device(config)
    out: Path = args.out or default_out(args, config).with_name(f"flat-{default_out(args, config).name}")
    _refuse_existing(out)
    if (out / "flat_summary.json").exists():
        fail(f"{out} already holds a run; choose another --out")
    start_run_dir(out, config, baseline="flat")
    result = train_flat(config, total_steps=config.pipeline.budget_steps, eval_episodes=config.pipeline.test_episodes)
    runs.save_checkpoint(out, flat_checkpoint(config, result.pop("net")))
    runs.write_json(out / "flat_summary.json", result)
    print(json.dumps(result, indent=2))
