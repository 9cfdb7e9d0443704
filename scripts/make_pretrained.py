#!/usr/bin/env python
"""Make the pretrained agent that ships with the package from a finished run.

    .venv/bin/python scripts/make_pretrained.py RUN_DIR [--out FILE] [--dtype float16|float32]

RUN_DIR is a ``flatland-train --inputs state`` run (its final agent, ``checkpoints/last.pt``) or a
pixel run with a state teacher (``checkpoints/teacher.pt``, the state hierarchy it distilled from).
The file keeps only what acting needs (see `flatland_tools.pretrained.weights`): a few hundred KB.
Written to the package's ``flatland_tools/pretrained/agent.pt`` (the default), it also rewrites that
folder's README.md with where the agent came from. Check it afterwards with
``flatland-play --agent FILE --episodes 20``.
"""

from __future__ import annotations

import argparse
import io
import os
import sys
from pathlib import Path
from typing import Any

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import torch

from flatland_tools import runs
from flatland_tools.cli.common import fail
from flatland_tools.pretrained import AGENT, pretrained_state
from flatland_tools.pretrained.weights import DTYPES, describe

TEACHER = "checkpoints/teacher.pt"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="make_pretrained.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="a finished flatland-train run directory")
    p.add_argument("--out", type=Path, default=AGENT, metavar="FILE", help=f"the file to write (default {AGENT})")
    p.add_argument(
        "--dtype",
        choices=sorted(DTYPES),
        default="float16",
        help="how the weights are stored: float16 halves the file (cast back to float32 on loading; actions "
        "differ from the run's by rounding), float32 keeps them exact; default float16",
    )
    p.add_argument(
        "--checkpoint",
        default=None,
        metavar="NAME",
        help=f"checkpoint inside RUN_DIR (default: {runs.CHECKPOINT} of a state run, {TEACHER} of a pixel run)",
    )
    p.add_argument("--note", default="", help="a sentence about the agent for the README (e.g. how good it is)")
    return p


def main(argv: list[str] | None = None) -> None:
    args = _parser().parse_args(argv)
    trainer, name = _load(args.run_dir, args.checkpoint)
    _check_scene(args.run_dir, trainer.config.scene)
    source = _source(args.run_dir, name, trainer)
    try:
        state = pretrained_state(trainer, source, args.dtype)
    except ValueError as exc:
        fail(f"{args.run_dir}: {exc}")
    buffer = io.BytesIO()
    torch.save(state, buffer)
    runs.atomic_write_bytes(args.out, buffer.getvalue())
    if args.out.resolve() == AGENT.resolve():
        runs.atomic_write_bytes(AGENT.parent / "README.md", readme(state, args.note).encode())
    print(describe(state, args.out))
    print(f"sequence: {' | '.join(state['sequence'])}")
    print(f"check it: flatland-play --agent {args.out} --episodes 20")


def _load(run_dir: Path, checkpoint: str | None) -> tuple[Any, str]:
    """The state hierarchy of `run_dir` and the checkpoint's name inside it; exit 2 if there is none."""
    from flatland_tools.agents.hierarchy.checkpoint import load_trainer

    if not run_dir.is_dir():
        fail(f"RUN_DIR {run_dir} does not exist")
    name = checkpoint or _default_checkpoint(run_dir)
    try:
        trainer = load_trainer(runs.load_checkpoint(run_dir, name), f"checkpoint {run_dir / name}")
    except (runs.RunDirError, ValueError, KeyError, TypeError) as exc:
        fail(f"{run_dir}: {exc}")
    if trainer.config.inputs != "state":
        fail(f"{run_dir / name} has inputs={trainer.config.inputs}; a pretrained agent is a state hierarchy")
    return trainer, name


def _default_checkpoint(run_dir: Path) -> str:
    """``checkpoints/last.pt`` of a state run, ``checkpoints/teacher.pt`` of a pixel run."""
    config = runs.read_json(run_dir / runs.CONFIG) if (run_dir / runs.CONFIG).is_file() else {}
    if isinstance(config, dict) and config.get("inputs", "state") != "state":
        if not (run_dir / TEACHER).is_file():
            fail(f"{run_dir} is a {config['inputs']} run without a state teacher ({TEACHER} is missing)")
        return TEACHER
    return runs.CHECKPOINT


def _check_scene(run_dir: Path, scene: str) -> None:
    """Exit 2 unless the run played a preset scene as the package defines it now (a fresh clone has
    the presets only)."""
    from flatland_tools.spec import PRESETS, resolve_scene
    from flatland_tools.spec.serialize import dumps

    if scene not in PRESETS:
        fail(f"{run_dir} played scene {scene!r}; a shipped agent must play a preset ({sorted(PRESETS)})")
    copy = run_dir / runs.SCENE
    if copy.is_file() and copy.read_text() != dumps(resolve_scene(scene)):
        fail(f"{run_dir}'s scene copy {copy} differs from preset {scene!r} as it is now; retrain on the preset")


def _source(run_dir: Path, checkpoint: str, trainer: Any) -> dict[str, Any]:
    """Where the agent came from (primitives): the run's folder name, checkpoint, settings, stage,
    env steps, and its success on the test layouts (state runs' final agents only) or validation."""
    stage = _json(run_dir / "stage.json")
    evaluation = _json(run_dir / "eval.json") if checkpoint == runs.CHECKPOINT else {}
    finished = stage.get("finished", {}) if isinstance(stage.get("finished"), dict) else {}
    validation = next((finished[s].get("validation") for s in ("practice", "polish") if s in finished), None)
    config = trainer.config
    return {
        "run": run_dir.resolve().name,
        "checkpoint": checkpoint,
        "backend": config.backend,
        "scene": config.scene,
        "seed": config.seed,
        "stage": stage.get("stage"),
        "env_steps": int(trainer.env_steps),
        "test_success": evaluation.get("overall_success"),
        "test_episodes": evaluation.get("episodes"),
        "validation_success": validation,
    }


def _json(path: Path) -> dict[str, Any]:
    try:
        data = runs.read_json(path)
    except runs.RunDirError:
        return {}
    return data if isinstance(data, dict) else {}


def readme(state: dict[str, Any], note: str = "") -> str:
    """The pretrained folder's README.md for the agent in `state`, with `note` under its origin."""
    src = state["source"]
    test = src.get("test_success")
    test_text = f"{test:.0%} of {src.get('test_episodes')} test layouts" if isinstance(test, float) else "not measured"
    note_text = f"\n{note.strip()}\n" if note.strip() else ""
    return f"""# The pretrained agent

`agent.pt` is the agent that `flatland-play --agent pretrained` runs: the weights of a state-input
hierarchy (the acting layers of each worker network along its sequence, the manager's Q-network),
its config and its sequence of macro-steps, stored as `{state["dtype"]}`; no optimizer state, replay
buffer or start-state pools. `torch.load(path, weights_only=True)` reads it;
`flatland_tools.pretrained.load_pretrained()` rebuilds a trainer from it.

## Where the shipped file came from

- checkpoint `{src["checkpoint"]}` of its run (stage `{src.get("stage")}`)
- scene `{src["scene"]}`, backend `{src["backend"]}`, {src["env_steps"]:,} env steps (its whole config is in `agent.pt`;
  which run it was: docs/experiments.md)
- sequence: {" | ".join(f"`{label}`" for label in state["sequence"])}
- success of the run's agent: {test_text}; validation {src.get("validation_success")}
{note_text}
## Making it again

    .venv/bin/python scripts/make_pretrained.py RUN_DIR            # a finished --inputs state run
    .venv/bin/python scripts/make_pretrained.py PIXEL_RUN_DIR      # uses its checkpoints/teacher.pt

writes this folder's `agent.pt` and this README; then check it with
`flatland-play --agent pretrained --episodes 20`.
"""


if __name__ == "__main__":
    try:
        main()
    except KeyboardInterrupt:
        sys.exit(130)
