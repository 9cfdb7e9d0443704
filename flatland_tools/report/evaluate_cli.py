"""``flatland-eval RUN_DIR [RUN_DIR ...]``: the paper's tables and figures for trained runs.

Reads each run's checkpoint (never writes into a run directory), evaluates the manager's greedy
macro-step sequence with the learned workers on seeded layouts, and writes into ``--out``:
``table1.md``/``table2.md`` (+ ``tables.json``) with the scripted oracle, a random policy and the
paper's numbers beside ours, ``fig4_rewards.png``, and a film strip + GIF of one success and one
failure.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from flatland_tools import runs


class RandomWorker:
    """Uniform random joint commands (the random-policy baseline), seeded."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def begin(self, world: Any, step: Any) -> None:
        pass

    def act(self, world: Any, step: Any, observe: Any) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, world.n_joints)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="flatland-eval", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("run_dirs", nargs="+", type=Path)
    p.add_argument("--backend", choices=("pymunk", "pybullet"), default=None, help="default: the run's backend")
    p.add_argument("--camera", choices=("schematic", "native"), default="schematic")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--out", type=Path, default=Path("evals/latest"))
    p.add_argument("--no-baselines", action="store_true", help="skip the oracle and random rows")
    return p


def main(argv: list[str] | None = None) -> None:
    args = _parser().parse_args(argv)
    from flatland_tools.agents.checkpoint import load_trainer
    from flatland_tools.agents.evaluate import LearnedWorker, evaluate_sequence
    from flatland_tools.oracle import t_tool_plan
    from flatland_tools.report.plots import reward_curves
    from flatland_tools.report.tables import sequences, table1, table2

    if args.episodes < 1:
        _fail("--episodes must be at least 1")
    trainers = []
    for run_dir in args.run_dirs:
        if not run_dir.is_dir():
            _fail(f"run directory {run_dir} does not exist")
        try:
            trainers.append((run_dir, load_trainer(runs.load_checkpoint(run_dir))))
        except (runs.RunDirError, ValueError, KeyError) as exc:
            _fail(f"cannot read {run_dir}: {exc}")
    rows: dict[str, dict[str, Any]] = {}
    curves: dict[str, list[float]] = {}
    inputs = {t.config.inputs for _, t in trainers}
    first = trainers[0][1]
    for run_dir, trainer in trainers:
        sequence = trainer.greedy_sequence()
        worker = LearnedWorker(trainer.workers, trainer.config.frame_stack)
        result = evaluate_sequence(
            trainer.config, sequence, worker, args.episodes, args.seed, args.backend, args.camera
        )
        rows[f"{run_dir.name} ({trainer.config.inputs})"] = result.to_dict()
        for macro in sequence:
            if macro.label in trainer.workers:
                curves[f"{run_dir.name}: {macro.label}"] = trainer.workers[macro.label].rewards
        print(f"{run_dir}: {' | '.join(result.sequence)} -> overall {result.overall_success:.0%}")
    if not args.no_baselines:
        plan = t_tool_plan(_scene(first))
        rows["scripted oracle"] = evaluate_sequence(
            first.config, plan, None, args.episodes, args.seed, args.backend, args.camera, max_worker_steps=300
        ).to_dict()
        rows["random policy"] = evaluate_sequence(
            first.config, plan, RandomWorker(args.seed), args.episodes, args.seed, args.backend, args.camera
        ).to_dict()
    mode = inputs.pop() if len(inputs) == 1 else None
    out: Path = args.out
    listing = "\n" + sequences(rows)
    runs.atomic_write_bytes(out / "table1.md", (table1(rows, mode) + listing).encode())
    runs.atomic_write_bytes(out / "table2.md", (table2(rows, mode) + listing).encode())
    runs.write_json(
        out / "tables.json", {k: {kk: vv for kk, vv in v.items() if kk != "per_episode"} for k, v in rows.items()}
    )
    reward_curves(curves, out / "fig4_rewards.png", "worker reward per sub-task")
    first_dir, first_trainer = trainers[0]
    first_row = rows[f"{first_dir.name} ({first_trainer.config.inputs})"]
    _write_episode_media(first_trainer, first_row, args, out)
    print((out / "table1.md").read_text())
    print((out / "table2.md").read_text())
    print(f"wrote {out}")


def _write_episode_media(trainer: Any, row: dict[str, Any], args: argparse.Namespace, out: Path) -> None:
    """Film strip (Fig. 5) and GIF of the first successful and the first failed evaluation episode,
    re-run with the same seed (the learned workers act greedily, so the episode repeats exactly)."""
    from flatland_tools.agents.evaluate import LearnedWorker, evaluate_sequence
    from flatland_tools.render import SchematicRenderer
    from flatland_tools.report.media import film_strip, write_animation, write_png

    renderer = SchematicRenderer(_scene(trainer))
    for kind, wanted in (("success", True), ("failure", False)):
        seeds = [e["seed"] for e in row["per_episode"] if e["success"] == wanted]
        if not seeds:
            continue
        frames: list[np.ndarray] = []

        def factory(env: Any, episode: int, frames: list[np.ndarray] = frames) -> Any:
            frames.append(renderer.render(env.world.body_poses()))
            return lambda: frames.append(renderer.render(env.world.body_poses()))

        worker = LearnedWorker(trainer.workers, trainer.config.frame_stack)
        sequence = trainer.greedy_sequence()
        evaluate_sequence(trainer.config, sequence, worker, 1, seeds[0], args.backend, args.camera, factory)
        write_png(film_strip(frames, count=8, columns=4), out / f"fig5_{kind}_strip.png")
        write_animation(frames[::2], out / f"episode_{kind}.gif", fps=10)


def _scene(trainer: Any) -> Any:
    from flatland_tools.spec import resolve_scene

    return resolve_scene(trainer.config.scene)


def _fail(message: str) -> None:
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(2)
