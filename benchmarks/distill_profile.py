"""Where distillation's time goes: a cProfile of `distill_trainer` on a run's state teacher.

Distils the teacher of a finished state-teacher run (its ``checkpoints/teacher.pt``, or its last
checkpoint for an ``--inputs state`` run) into pixel students with the given DAgger settings, on one
core, under cProfile, and prints the seconds and share of the whole in each part:

* students' training: `_fit_epoch` (imitation-loss minibatches), and inside it the autograd
  backward pass and the optimizer step;
* conv2d forward: every convolution, students' training and acting alike;
* image to float: `preprocess_image` (uint8 channel-last frames to float channel-first);
* teacher labels and students acting: the forward passes that choose and label actions;
* world step and drawing: `World.step` and the schematic renderer.

Parts overlap (a forward pass in training holds conv2d time), so shares need not add up to 100%.

    .venv/bin/python benchmarks/distill_profile.py RUN_DIR [--inputs vision+proprio] \
        [--rounds 2] [--epochs 6] [--final-epochs 0] [--steps 2048]

RUN_DIR: a flatland-train run past its teacher's stages, e.g. ``runs/main`` after ``bash scripts/run.sh``.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import sys
import time
from pathlib import Path

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import torch

from flatland_tools import runs
from flatland_tools.agents.hierarchy.checkpoint import load_trainer
from flatland_tools.agents.hierarchy.distill import DistillConfig, distill_trainer
from flatland_tools.agents.hierarchy.pipeline import TEACHER

# (label, file name ending, function name, time kind): "ct" cumulative (with callees), "tt" own time.
PARTS = (
    ("students' training (_fit_epoch)", "distill.py", "_fit_epoch", "ct"),
    ("  autograd backward", "", "run_backward", "tt"),
    ("  optimizer step (Adam)", "adam.py", "adam", "ct"),
    ("conv2d forward (training and acting)", "", "conv2d", "tt"),
    ("image to float (preprocess_image)", "networks.py", "preprocess_image", "ct"),
    ("teacher labels (_teacher_labels)", "distill.py", "_teacher_labels", "ct"),
    ("greedy forward passes (_act_batch)", "distill.py", "_act_batch", "ct"),
    ("world step (World.step)", "world.py", "step", "ct"),
    ("drawing (SchematicRenderer.render)", "render.py", "render", "ct"),
)


def part_seconds(stats: pstats.Stats, file_end: str, name: str, kind: str) -> float:
    """Seconds of every profiled function called `name` whose file ends with `file_end` ("" for C
    built-ins and methods, matched by `name` inside their description)."""
    total = 0.0
    for (filename, _line, func), (_cc, _nc, tt, ct, _callers) in stats.stats.items():  # type: ignore[attr-defined]
        python_hit = bool(file_end) and filename.endswith(file_end) and func == name
        builtin_hit = not file_end and filename == "~" and name in func
        if python_hit or builtin_hit:
            total += tt if kind == "tt" else ct
    return total


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a flatland-train run directory past its teacher's stages")
    parser.add_argument("--inputs", default="vision+proprio", choices=("vision+proprio", "vision"))
    parser.add_argument("--rounds", type=int, default=2, help="DAgger rounds per macro-step")
    parser.add_argument("--steps", type=int, default=2048, help="labelled env steps per round")
    parser.add_argument("--epochs", type=int, default=6, help="training after each round, in rounds' labels")
    parser.add_argument("--final-epochs", type=int, default=0, help="passes over all labels at the end")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    name = TEACHER if (args.run / TEACHER).is_file() else runs.CHECKPOINT
    try:
        teacher = load_trainer(runs.load_checkpoint(args.run, name), f"checkpoint {args.run / name}", device="cpu")
    except (runs.RunDirError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    dcfg = DistillConfig(
        rounds=args.rounds,
        steps_per_round=args.steps,
        epochs=args.epochs,
        final_epochs=args.final_epochs,
        seed=teacher.config.seed,
    )
    profile = cProfile.Profile()
    start = time.perf_counter()
    profile.enable()
    distill_trainer(teacher, args.inputs, dcfg, log=lambda *_: None)
    profile.disable()
    wall = time.perf_counter() - start
    stats = pstats.Stats(profile)
    print(f"distillation of {args.run / name} into {args.inputs}: {dcfg}")
    print(f"{'part':<40} {'seconds':>9} {'share':>7}")
    print(f"{'all (wall-clock, under the profiler)':<40} {wall:>9.1f} {1:>7.0%}")
    for label, file_end, func, kind in PARTS:
        seconds = part_seconds(stats, file_end, func, kind)
        print(f"{label:<40} {seconds:>9.1f} {seconds / wall:>7.0%}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
