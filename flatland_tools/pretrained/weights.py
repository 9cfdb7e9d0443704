"""Pretrained-agent files: the weights a state-input hierarchy needs to act, and nothing it needs to train.

A file (``torch.save`` of a dict of tensors and Python primitives, so ``torch.load(weights_only=True)``
reads it) holds:

* ``format``: `PRETRAINED_FORMAT`; ``dtype``: the weights' storage type (``float16`` halves the
  file; they are cast back to float32 on loading);
* ``config``: the run's `HRLConfig` as a dict (its scene is a preset name, so the file plays on a
  fresh clone);
* ``sequence``: the labels of the macro-steps the run's agent runs (`HRLTrainer.sequence` when the
  file was made);
* ``workers``: per worker along that sequence (key as in `HRLTrainer.workers`), the acting part
  of its network's state_dict (the actor's layers and ``log_std``; the critic only trains);
* ``manager``: ``{"q": the DDQN's Q-network state_dict}`` (no target network, optimizer or replay);
* ``source``: where it came from (run folder name, checkpoint, stage, test success, env steps).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

if TYPE_CHECKING:
    from flatland_tools.agents.hierarchy.trainer import HRLTrainer

PRETRAINED_FORMAT = "flatland_tools.pretrained/1"
DTYPES = {"float16": torch.float16, "float32": torch.float32}
TRAINING_ONLY = ("critic.",)
"""Prefixes of worker-network parameters that acting does not read (the value head)."""


def _acting_weights(net: torch.nn.Module, dtype: torch.dtype) -> dict[str, torch.Tensor]:
    """`net`'s state_dict without the `TRAINING_ONLY` entries, cast to `dtype`."""
    return {
        name: tensor.detach().to("cpu", dtype).clone()
        for name, tensor in net.state_dict().items()
        if not name.startswith(TRAINING_ONLY)
    }


def _sequence_workers(trainer: HRLTrainer, labels: list[str]) -> list[str]:
    """Keys of the trainer's workers that carry out `labels` from the root, at the abstract states the
    sequence passes through (a node-specific drag worker only where the sequence drags)."""
    from flatland_tools.agents.hierarchy.plan_places import sequence_worker_keys

    keys = [key for key in sequence_worker_keys(trainer) if key in trainer.workers]
    wanted = set(labels)
    return keys or [key for key in trainer.workers if key.partition(" @ ")[0] in wanted]


def pretrained_state(trainer: HRLTrainer, source: dict[str, Any], dtype: str = "float16") -> dict[str, Any]:
    """The content of a pretrained-agent file for `trainer` (an `HRLTrainer` with state inputs);
    `source` (primitives) says where it came from. ``ValueError`` for pixel inputs or an unknown `dtype`."""
    if dtype not in DTYPES:
        raise ValueError(f"dtype must be one of {sorted(DTYPES)}, got {dtype!r}")
    config = trainer.config
    if config.inputs != "state":
        raise ValueError(f"a pretrained agent is a state-input hierarchy, but this one has inputs={config.inputs}")
    labels = [m.label for m in trainer.sequence()]
    cast = DTYPES[dtype]
    return {
        "format": PRETRAINED_FORMAT,
        "dtype": dtype,
        "config": {**config.to_dict(), "device": "auto"},  # whatever it trained on, it acts anywhere
        "sequence": labels,
        "workers": {key: _acting_weights(trainer.workers[key].net, cast) for key in _sequence_workers(trainer, labels)},
        "manager": {"q": {k: v.detach().to("cpu", cast).clone() for k, v in trainer.manager.q.state_dict().items()}},
        "source": dict(source),
    }


def read_pretrained(path: Path) -> dict[str, Any]:
    """The dict in `path` (``weights_only=True``); ``ValueError`` naming the file if it is missing,
    corrupt or not a pretrained-agent file."""
    if not path.is_file():
        raise ValueError(f"no pretrained agent at {path} (make one with scripts/make_pretrained.py RUN_DIR)")
    try:
        state = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as exc:  # torch raises many types for truncated or foreign files
        raise ValueError(
            f"{path} is corrupt or not a pretrained-agent file: {' '.join(str(exc).split())[:200]}"
        ) from exc
    if not isinstance(state, dict) or state.get("format") != PRETRAINED_FORMAT:
        found = state.get("format") if isinstance(state, dict) else type(state).__name__
        raise ValueError(f"{path} is not a pretrained-agent file (format {found!r}, expected {PRETRAINED_FORMAT!r})")
    return state


def load_pretrained(path: Path, device: str = "auto") -> HRLTrainer:
    """An `HRLTrainer` that acts as the file's agent on `device` (``auto``, ``cpu``, ``cuda[:N]``): its
    workers' acting weights (float32), its manager's Q-network, and ``sequence()`` returning the
    file's sequence. ``ValueError`` naming `path` if the file is missing, corrupt, or its weights do
    not fit its scene (or the device is not on this machine)."""
    from flatland_tools.agents.config import HRLConfig
    from flatland_tools.agents.hierarchy.checkpoint import load_module
    from flatland_tools.agents.hierarchy.trainer import HRLTrainer

    state = read_pretrained(path)
    source = f"pretrained agent {path}"
    try:
        config = HRLConfig.from_dict({**state["config"], "plan": "ways_home", "device": device})  # plan: chosen_plan
        trainer = HRLTrainer(config)
        by_label = {m.label: m for m in trainer.macro_steps}
        unknown = [label for label in state["sequence"] if label not in by_label]
        if unknown:
            raise ValueError(f"{source} plays macro-steps {unknown} that scene {config.scene} does not have")
        q = {k: v.float() for k, v in state["manager"]["q"].items()}
        load_module(trainer.manager.q, q, "manager Q-network", state["config"], source, "that scene's macro-steps")
        trainer.manager.q_target.load_state_dict(trainer.manager.q.state_dict())
        for key, weights in state["workers"].items():
            _load_worker(trainer, by_label, key, weights, state["config"], source)
        trainer.chosen_plan = tuple(state["sequence"])
    except (KeyError, TypeError, AttributeError) as exc:
        raise ValueError(f"{source} is incomplete or malformed: {type(exc).__name__}: {exc}") from exc
    return trainer


def _load_worker(
    trainer: Any, by_label: dict[str, Any], key: str, weights: dict[str, torch.Tensor], config: dict, source: str
) -> None:
    """Worker `key`'s network: its fresh parameters overwritten by the stored acting ones (float32)."""
    from flatland_tools.agents.hierarchy.checkpoint import load_module

    label, _, bits = key.partition(" @ ")
    if label not in by_label:
        raise ValueError(f"{source} has a worker for {label!r}, which scene {config.get('scene')} does not have")
    worker = trainer.worker(by_label[label], tuple(int(b) for b in bits) if bits else None)
    full = worker.net.state_dict()
    full.update({name: tensor.float() for name, tensor in weights.items()})
    load_module(worker.net, full, f"worker network for {label!r}", config, source)


def describe(state: dict[str, Any], path: Path) -> str:
    """One line about a pretrained-agent file: size, macro-steps, workers, where it came from."""
    src = state.get("source", {})
    success = src.get("test_success")
    shown = "unknown" if not isinstance(success, int | float) or math.isnan(success) else f"{success:.0%}"
    return (
        f"{path} ({path.stat().st_size / 1024:.0f} KiB, {state['dtype']}): {len(state['sequence'])} macro-steps, "
        f"{len(state['workers'])} workers, from run {src.get('run', '?')} ({src.get('checkpoint', '?')}), "
        f"test success there {shown}"
    )
