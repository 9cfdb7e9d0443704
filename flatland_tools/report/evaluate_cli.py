"""``flatland-eval RUN_DIR [RUN_DIR ...] [--baseline-run DIR ...]``: the paper's tables and figures.

Reads each run's checkpoint (never writes into a run directory) and evaluates it on the same seeded
layouts (``--seed`` + episode index), backend and camera:

* a hierarchical run (``flatland-train``): the run's macro-step sequence (`HRLTrainer.sequence`:
  the plan through the discovered transitions, else the manager's greedy one) with the learned
  workers; one column per run, and, when several runs share an input mode, one column
  ``ours, MODE (N seeds)`` of mean ± std across them (``--no-per-run`` shows only those);
* a flat-baseline run (``flatland-train --baseline flat``, given as RUN_DIR or ``--baseline-run``):
  the flat PPO policy greedily on the whole task (ToolEnv, 4000 control steps at most), a
  ``flat PPO`` column with overall success and steps (no sub-tasks: it has no macro-steps).

Writes into ``--out``: ``table1.md``/``table2.md`` (+ ``tables.json``, every column including the
per-run ones) with the scripted oracle, a random policy and the paper's numbers beside ours,
``fig4_rewards.png``, a film strip + GIF of one success and one failure of the first hierarchical
run, and ``command.txt`` (the command that made them). A missing or corrupt run, or a checkpoint
that does not fit its scene and inputs, stops with a message and exit code 2 before anything is
written.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flatland_tools import runs
from flatland_tools.spec.layout_ranges import TEST

if TYPE_CHECKING:
    from flatland_tools.agents.hierarchy.trainer import HRLTrainer


class RandomWorker:
    """Uniform random joint commands (the random-policy baseline), seeded."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def begin(self, world: Any, step: Any) -> None:
        pass

    def act(self, world: Any, step: Any, observe: Any) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, world.n_joints)


@dataclass
class LoadedRun:
    """One run directory given to flatland-eval: its table column name, config and agent."""

    path: Path
    name: str
    config: Any
    """The `HRLConfig` the run was trained with."""
    trainer: Any = None
    """`HRLTrainer` of a hierarchical run (None for a flat baseline)."""
    flat: Any = None
    """`FlatPolicy` of a flat-baseline run (None for a hierarchical one)."""
    camera: str = "schematic"
    """The camera it is evaluated with (its training camera unless ``--camera ... --transfer``)."""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="flatland-eval", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "run_dirs", nargs="*", type=Path, metavar="RUN_DIR", help="hierarchical or flat-baseline run directories"
    )
    p.add_argument(
        "--baseline-run",
        action="append",
        type=Path,
        default=[],
        metavar="DIR",
        help="a flat-baseline run directory (flatland-train --baseline flat); repeatable",
    )
    p.add_argument("--backend", choices=("pymunk", "pybullet"), default=None, help="default: each run's backend")
    p.add_argument(
        "--device", choices=("auto", "cpu", "cuda"), default="auto", help="where the networks act (auto: a GPU if any)"
    )
    p.add_argument(
        "--camera",
        choices=("schematic", "native"),
        default=None,
        help="what draws the images (default: the camera each run was trained on; native needs pybullet)",
    )
    p.add_argument(
        "--transfer",
        action="store_true",
        help="allow a camera other than the one a pixel run was trained on (a transfer experiment)",
    )
    p.add_argument("--episodes", type=int, default=100, help="seeded layouts per agent")
    p.add_argument(
        "--seed",
        type=int,
        default=TEST.seed(0),
        help=f"layout of episode i is seed + i (default {TEST.seed(0)}: the test layouts, which no training reads)",
    )
    p.add_argument("--out", type=Path, default=Path("evals/latest"), help="output folder (not inside a run dir)")
    p.add_argument("--no-baselines", action="store_true", help="skip the oracle and random rows")
    p.add_argument(
        "--no-per-run",
        action="store_true",
        help="show only the mean ± std column of input modes with several runs (tables.json keeps every run)",
    )
    return p


def main(argv: list[str] | None = None) -> None:
    """Parse `argv` (default ``sys.argv[1:]``), evaluate every run, write the tables and figures."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = _parser().parse_args(argv)
    _check_args(args)
    loaded = _load_runs(args)
    hierarchical = [r for r in loaded if r.trainer is not None]
    per_run = {r.name: _evaluate_hierarchical(r, args) for r in hierarchical}
    aggregates = _aggregates(hierarchical, per_run)
    flat_rows = {r.name: _evaluate_flat_run(r, args) for r in loaded if r.flat is not None}
    baselines = {} if args.no_baselines else _baseline_rows(loaded[0], args)
    shown = {**_shown_per_run(hierarchical, per_run, aggregates, args.no_per_run), **aggregates, **flat_rows}
    _write_tables({**shown, **baselines}, {**per_run, **aggregates, **flat_rows, **baselines}, loaded, args)
    runs.atomic_write_bytes(args.out / "command.txt", (shlex.join(["flatland-eval", *argv]) + "\n").encode())
    if hierarchical:
        _write_curves(hierarchical, args.out)
        _write_episode_media(hierarchical[0], per_run[hierarchical[0].name], args, args.out)
    print((args.out / "table1.md").read_text())
    print((args.out / "table2.md").read_text())
    print(f"wrote {args.out}")


def _check_args(args: argparse.Namespace) -> None:
    if args.episodes < 1:
        _fail(f"--episodes must be at least 1, got {args.episodes}")
    if not 0 <= args.seed < 2**63 - args.episodes:
        _fail(f"--seed must be between 0 and 2**63 - episodes, got {args.seed}")
    if args.seed not in TEST or args.seed + args.episodes - 1 not in TEST:
        note = f"note: layouts {args.seed}.. are not (all) in the test range {TEST.start}..{TEST.stop - 1}"
        print(note, file=sys.stderr)
    if not args.run_dirs and not args.baseline_run:
        _fail("give at least one RUN_DIR (or --baseline-run DIR)")
    out = args.out.resolve()
    for run_dir in [*args.run_dirs, *args.baseline_run]:
        if out == run_dir.resolve() or run_dir.resolve() in out.parents:
            _fail(f"--out {args.out} is inside run directory {run_dir}; flatland-eval never writes into a run")


def _load_runs(args: argparse.Namespace) -> list[LoadedRun]:
    """Every run of the command line (RUN_DIRs in order, then --baseline-run DIRs), or exit 2."""
    loaded: list[LoadedRun] = []
    names: set[str] = set()
    for run_dir, flat_only in [(d, False) for d in args.run_dirs] + [(d, True) for d in args.baseline_run]:
        try:
            run = _load_run(run_dir, flat_only, names, args.device)
        except (runs.RunDirError, ValueError, KeyError, TypeError) as exc:
            _fail(f"cannot evaluate {run_dir}: {exc}")
        run.camera = _camera(run, args)
        names.add(run.name)
        loaded.append(run)
    return loaded


def _camera(run: LoadedRun, args: argparse.Namespace) -> str:
    """The camera `run` is evaluated with, or exit 2 on a camera the backend lacks or (for a pixel
    run, without ``--transfer``) one it was not trained on."""
    backend = args.backend or run.config.backend
    trained = run.config.image_camera()
    camera = args.camera or (trained if trained != "native" or backend == "pybullet" else None)
    if camera is None:
        _fail(
            f"{run.path} was trained on PyBullet's native camera, which {backend} lacks: "
            "evaluate it on --backend pybullet, or pass --camera schematic --transfer"
        )
    if camera == "native" and backend != "pybullet":
        _fail(f"--camera native needs the pybullet backend, but {run.path} would be evaluated on {backend}")
    if camera != trained and run.config.inputs != "state" and not args.transfer:
        _fail(
            f"{run.path} was trained on the {trained} camera, not {camera}: "
            "add --transfer to evaluate it on another camera on purpose"
        )
    return camera


def _load_run(run_dir: Path, flat_only: bool, taken: set[str], device: str = "auto") -> LoadedRun:
    """Load one run directory (read-only); ``RunDirError``/``ValueError`` say what is wrong."""
    from flatland_tools.agents.flat import is_flat_run, load_flat_policy

    if not run_dir.is_dir():
        raise runs.RunDirError(f"run directory {run_dir} does not exist")
    state = runs.load_checkpoint(run_dir)
    if flat_only or is_flat_run(run_dir, state):
        flat = load_flat_policy(run_dir, state, device)
        name = _unique(f"flat PPO: {run_dir.name} ({flat.config.inputs})", run_dir, taken)
        return LoadedRun(run_dir, name, flat.config, flat=flat)
    trainer = _load_hierarchical(run_dir, state, device)
    name = _unique(f"{run_dir.name} ({trainer.config.inputs})", run_dir, taken)
    return LoadedRun(run_dir, name, trainer.config, trainer=trainer)


def _load_hierarchical(run_dir: Path, state: dict[str, Any], device: str = "auto") -> HRLTrainer:
    """The `HRLTrainer` of a hierarchical checkpoint, after checking it against ``config.json``."""
    from flatland_tools.agents.hierarchy.checkpoint import check_format, load_trainer, shape_mismatch, trained_with

    source = f"checkpoint {run_dir / runs.CHECKPOINT}"
    check_format(state)
    path = run_dir / runs.CONFIG
    if path.is_file():
        listed = runs.read_json(path)
        if not isinstance(listed, dict):
            raise runs.RunDirError(f"{path} is not a JSON object of HRLConfig fields")
        runs.name_recorded_scene(state, listed.get("scene"))
        if shape_mismatch(state["config"], listed):
            trained = trained_with(state["config"])
            raise ValueError(f"{source} was trained with {trained} but {path} says {trained_with(listed)}")
    trainer = load_trainer(state, source, device=device)
    if path.is_file():  # the run's own copy of its scene, not the file it started from
        trainer.config.scene = runs.run_scene(run_dir, listed["scene"], warn=lambda m: print(m, file=sys.stderr))
    return trainer


def _unique(name: str, run_dir: Path, taken: set[str]) -> str:
    """`name`, or (when two runs share a folder name) the same with the full path."""
    return name if name not in taken else name.replace(run_dir.name, str(run_dir), 1)


def _evaluate_hierarchical(run: LoadedRun, args: argparse.Namespace) -> dict[str, Any]:
    from flatland_tools.agents.hierarchy.evaluate import LearnedWorker, evaluate_sequence

    trainer = run.trainer
    sequence = trainer.sequence()
    worker = LearnedWorker(trainer.workers, trainer.config.frame_stack, trainer.worker_key)
    common = (args.episodes, args.seed, args.backend, run.camera)
    title = f"{run.name}"
    result = evaluate_sequence(trainer.config, sequence, worker, *common, progress=title)
    print(f"{run.path}: {' | '.join(result.sequence)} -> overall {result.overall_success:.0%}")
    greedy = trainer.greedy_sequence()
    if greedy == sequence:
        greedy_success = result.overall_success
    else:  # the DDQN's own greedy sequence, beside the plan's
        title = f"{run.name}, DDQN greedy"
        greedy_success = evaluate_sequence(trainer.config, greedy, worker, *common, progress=title).overall_success
        print(f"{run.path}: the DDQN's greedy sequence -> overall {greedy_success:.0%}")
    return {
        **result.to_dict(),
        "greedy_overall_success": greedy_success,
        "greedy_sequence": [m.label for m in greedy],
    }


def _evaluate_flat_run(run: LoadedRun, args: argparse.Namespace) -> dict[str, Any]:
    from flatland_tools.agents.flat import evaluate_flat

    result = evaluate_flat(run.flat, args.episodes, args.seed, args.backend, run.camera)
    print(f"{run.path}: flat PPO -> overall {result.overall_success:.0%}")
    return result.to_dict()


def _aggregates(hierarchical: list[LoadedRun], per_run: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """One mean ± std row per input mode that has two or more hierarchical runs."""
    from flatland_tools.report.tables import aggregate, aggregate_name

    by_mode: dict[str, list[str]] = {}
    for run in hierarchical:
        by_mode.setdefault(run.config.inputs, []).append(run.name)
    return {
        aggregate_name(mode, len(names)): aggregate(names, [per_run[n] for n in names])
        for mode, names in by_mode.items()
        if len(names) >= 2
    }


def _shown_per_run(
    hierarchical: list[LoadedRun], per_run: dict[str, Any], aggregates: dict[str, Any], no_per_run: bool
) -> dict[str, Any]:
    """The per-run columns to show: all, or (`no_per_run`) those not covered by an aggregate."""
    covered = {n for row in aggregates.values() for n in row["run_names"]} if no_per_run else set()
    return {r.name: per_run[r.name] for r in hierarchical if r.name not in covered}


def _baseline_rows(run: LoadedRun, args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    """The scripted oracle's and a random policy's rows on the T plan of `run`'s scene."""
    from flatland_tools.agents.hierarchy.evaluate import evaluate_sequence
    from flatland_tools.oracle import t_tool_plan
    from flatland_tools.spec import resolve_scene

    config = run.config
    plan = t_tool_plan(resolve_scene(config.scene))
    common = (args.episodes, args.seed, args.backend, run.camera)
    return {
        "scripted oracle": evaluate_sequence(
            config, plan, None, *common, max_worker_steps=300, progress="scripted oracle"
        ).to_dict(),
        "random policy": evaluate_sequence(
            config, plan, RandomWorker(args.seed), *common, progress="random policy"
        ).to_dict(),
    }


def _write_tables(
    shown: dict[str, Any], every: dict[str, Any], loaded: list[LoadedRun], args: argparse.Namespace
) -> None:
    """``table1.md``/``table2.md`` of the `shown` columns; ``tables.json`` of `every` column."""
    from flatland_tools.report.tables import sequences, table1, table2

    modes = list(dict.fromkeys(r.config.inputs for r in loaded))
    listing = "\n" + sequences(shown)
    runs.atomic_write_bytes(args.out / "table1.md", (table1(shown, modes) + listing).encode())
    runs.atomic_write_bytes(args.out / "table2.md", (table2(shown, modes) + listing).encode())
    runs.write_json(
        args.out / "tables.json", {k: {kk: vv for kk, vv in v.items() if kk != "per_episode"} for k, v in every.items()}
    )


def _write_curves(hierarchical: list[LoadedRun], out: Path) -> None:
    """Fig. 4: each run's worker reward curves for the macro-steps of its greedy sequence."""
    from flatland_tools.report.plots import reward_curves

    curves: dict[str, list[float]] = {}
    for run in hierarchical:
        labels = {m.label for m in run.trainer.sequence()}
        for key, worker in run.trainer.workers.items():
            if worker.macro.label in labels:
                curves[f"{run.path.name}: {key}"] = worker.rewards
    reward_curves(curves, out / "fig4_rewards.png", "worker reward per sub-task")


def _write_episode_media(run: LoadedRun, row: dict[str, Any], args: argparse.Namespace, out: Path) -> None:
    """Film strip (Fig. 5) and GIF of the first successful and the first failed evaluation episode,
    re-run with the same seed (the learned workers act greedily, so the episode repeats exactly),
    filmed with the camera the run was evaluated with (PyBullet's own for ``native``)."""
    from flatland_tools.agents.hierarchy.evaluate import LearnedWorker, evaluate_sequence
    from flatland_tools.demo import frame_source
    from flatland_tools.report.media import film_strip, write_animation, write_png

    trainer = run.trainer
    for kind, wanted in (("success", True), ("failure", False)):
        seeds = [e["seed"] for e in row["per_episode"] if e["success"] == wanted]
        if not seeds:
            continue
        frames: list[np.ndarray] = []

        def factory(env: Any, episode: int, frames: list[np.ndarray] = frames) -> Any:
            grab = frame_source(env, run.camera)
            frames.append(grab())
            return lambda: frames.append(grab())

        worker = LearnedWorker(trainer.workers, trainer.config.frame_stack, trainer.worker_key)
        sequence = trainer.sequence()
        evaluate_sequence(trainer.config, sequence, worker, 1, seeds[0], args.backend, run.camera, factory)
        write_png(film_strip(frames, count=8, columns=4), out / f"fig5_{kind}_strip.png")
        write_animation(frames[::2], out / f"episode_{kind}.gif", fps=10)


def _fail(message: str) -> None:
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(2)
