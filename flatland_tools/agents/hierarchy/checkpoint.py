"""Checkpoints of a hierarchical run: tensors and Python primitives only, so that
``torch.load(weights_only=True)`` reads them; world states are stored as dicts of tensors.

:func:`trainer_state_dict` / :func:`load_trainer` save and resume a run exactly;
:func:`init_trainer_from` starts a new run (e.g. on another backend) from a run's manager, novelty
counts and worker networks. A network that does not fit the configured scene and input mode raises
``ValueError`` naming the inputs and scene the checkpoint says it was trained with.

Tensors are saved on the CPU whatever device the run trained on (`agents.devices.to_cpu`), and a
run is rebuilt on the device its config names (or the one a caller asks for), so a run trained on a
GPU resumes and is evaluated on a machine without one.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch

from flatland_tools.agents.config import HRLConfig, deep_merge
from flatland_tools.agents.devices import to_cpu
from flatland_tools.agents.hierarchy.trainer import HRLTrainer
from flatland_tools.backends import BackendState
from flatland_tools.world import WorldState

HRL_FORMAT = "flatland_tools.hrl/1"
"""The ``format`` key of a hierarchical run's checkpoint."""

SHAPE_KEYS = ("inputs", "scene")
"""Config fields the networks' shapes depend on: a checkpoint only fits a run with the same values."""


def world_state_to_dict(state: WorldState) -> dict[str, Any]:
    b = state.backend
    return {
        "time": b.time,
        "poses": torch.from_numpy(b.poses.copy()),
        "velocities": torch.from_numpy(b.velocities.copy()),
        "joint_angles": torch.from_numpy(b.joint_angles.copy()),
        "joint_velocities": torch.from_numpy(b.joint_velocities.copy()),
        "commands": torch.from_numpy(b.commands.copy()),
        "connections": [list(c) for c in b.connections],
        "weld_poses": [[list(k), list(v)] for k, v in b.weld_poses.items()],
        "blocked": sorted(list(p) for p in state.blocked),
        "history": list(state.history),
    }


def world_state_from_dict(data: dict[str, Any]) -> WorldState:
    backend = BackendState(
        time=float(data["time"]),
        poses=data["poses"].numpy().copy(),
        velocities=data["velocities"].numpy().copy(),
        joint_angles=data["joint_angles"].numpy().copy(),
        joint_velocities=data["joint_velocities"].numpy().copy(),
        commands=data["commands"].numpy().copy(),
        connections=tuple(tuple(c) for c in data["connections"]),
        weld_poses={tuple(k): tuple(v) for k, v in data["weld_poses"]},
    )
    history = tuple(data.get("history", ()))  # checkpoints from before histories have none
    return WorldState(backend, frozenset(tuple(p) for p in data["blocked"]), history)


def trainer_state_dict(trainer: HRLTrainer) -> dict[str, Any]:
    """Everything needed to resume the run exactly where it stopped."""
    return {
        "format": HRL_FORMAT,
        "config": trainer.config.to_dict(),
        "iteration": trainer.iteration,
        "env_steps": trainer.env_steps,
        "node": list(trainer.node),
        "depth": trainer.depth,
        "manager": trainer.manager.state_dict(),
        "novelty": trainer.novelty.state_dict(),
        "workers": {
            label: {
                "net": to_cpu(w.net.state_dict()),
                "optimizer": to_cpu(w.optimizer.state_dict()),
                "steps": w.steps,
                "rewards": list(w.rewards),
                "success": list(w.success),
            }
            for label, w in trainer.workers.items()
        },
        "pools": [[list(node), [world_state_to_dict(s) for s in states]] for node, states in trainer.pools.items()],
        "competence": [[list(node), action, c] for (node, action), c in trainer.competence.items()],
        "fruitless": [[list(node), action, n] for (node, action), n in trainer.fruitless.items()],
        "reached": [[list(node), action, list(nxt), rate] for (node, action), (nxt, rate) in trainer.reached.items()],
        "edges": [
            [list(node), action, list(nxt), rate, steps] for (node, action), (nxt, rate, steps) in trainer.edges.items()
        ],
        "goal_paths": [[list(h), wins, n] for h, (wins, n) in trainer.goal_paths.items()],
        "plan_pools": [[list(h), [world_state_to_dict(s) for s in states]] for h, states in trainer.plan_pools.items()],
        "plan_nodes": [[list(h), list(node)] for h, node in trainer.plan_nodes.items()],
        "plan_tallies": [[list(plan), list(rounds)] for plan, rounds in trainer.plan_tallies.items()],
        "chosen_plan": None if trainer.chosen_plan is None else list(trainer.chosen_plan),
        "rng": trainer.rng.bit_generator.state,
        "torch_rng": torch.get_rng_state(),
    }


def _goal_paths(state: Mapping[str, Any]) -> dict[tuple[str, ...], list[int]]:
    """`HRLTrainer.goal_paths` from a checkpoint (empty for checkpoints from before it)."""
    return {tuple(h): [int(w), int(n)] for h, w, n in state.get("goal_paths", [])}


def trained_with(config: Mapping[str, Any]) -> str:
    """``inputs=X on scene=Y``: the settings a checkpoint's networks were built for."""
    return f"inputs={config.get('inputs')} on scene={config.get('scene')}"


def shape_mismatch(trained: Mapping[str, Any], wanted: Mapping[str, Any]) -> list[str]:
    """The `SHAPE_KEYS` whose value in `wanted` (when given, not None) differs from `trained`'s."""
    return [k for k in SHAPE_KEYS if wanted.get(k) is not None and wanted[k] != trained.get(k)]


def check_format(state: Mapping[str, Any]) -> None:
    """Raise ``ValueError`` unless `state` is a hierarchical checkpoint."""
    if state.get("format") != HRL_FORMAT:
        found = state.get("format")
        raise ValueError(f"not a flatland_tools HRL checkpoint (format {found!r}, expected {HRL_FORMAT!r})")


def load_module(
    module: Any,
    data: Mapping[str, Any],
    what: str,
    config: Mapping[str, Any],
    source: str = "checkpoint",
    hint: str = "that environment (different observation or action spaces?)",
) -> None:
    """``module.load_state_dict(data)``; a shape or key mismatch raises ``ValueError`` that names
    `source` (e.g. "checkpoint runs/x/checkpoints/last.pt"), `what` (e.g. "worker network for
    'right.hand -> crossbar.1'"), the settings of the checkpoint's `config`, and what it should fit."""
    try:
        module.load_state_dict(data)
    except RuntimeError as exc:
        detail = " ".join(str(exc).split())
        raise ValueError(
            f"{source} was trained with {trained_with(config)} but its {what} does not fit {hint}: {detail[:400]}"
        ) from exc


def _load_manager(trainer: HRLTrainer, state: Mapping[str, Any], config: Mapping[str, Any], source: str) -> None:
    load_module(trainer.manager, state, "manager network", config, source, hint="that scene's macro-steps")


def _load_workers(
    trainer: HRLTrainer, workers: Mapping[str, Any], config: Mapping[str, Any], source: str, records: bool
) -> None:
    """Worker networks + optimizers from a checkpoint; with `records`, also their training record."""
    labels = {m.label: m for m in trainer.macro_steps}
    for key, data in workers.items():
        label, _, bits = key.partition(" @ ")  # node-specific workers: "target -> goal @ 0100..."
        if label not in labels:
            raise ValueError(f"{source} has a worker for {label!r}, which scene {config.get('scene')} does not have")
        worker = trainer.worker(labels[label], tuple(int(b) for b in bits) if bits else None)
        load_module(worker.net, data["net"], f"worker network for {label!r}", config, source)
        worker.optimizer.load_state_dict(data["optimizer"])
        if records:
            worker.steps, worker.rewards = int(data["steps"]), list(data["rewards"])
            worker.success = list(data["success"])


def load_trainer(state: dict[str, Any], source: str = "checkpoint", device: str | None = None) -> HRLTrainer:
    """Rebuild an `HRLTrainer` from `trainer_state_dict` output, on `device` (``auto``, ``cpu``,
    ``cuda[:N]``; None: the one its config names); ``ValueError`` (naming `source`, e.g.
    "checkpoint PATH") if it is not one, its networks do not fit its scene and inputs, or the device
    is not on this machine."""
    check_format(state)
    recorded = state["config"] if device is None else {**state["config"], "device": device}
    trainer = HRLTrainer(HRLConfig.from_dict(recorded))
    trainer.iteration = int(state["iteration"])
    trainer.env_steps = int(state["env_steps"])
    trainer.node = tuple(state["node"])
    trainer.depth = int(state["depth"])
    _load_manager(trainer, state["manager"], state["config"], source)
    trainer.novelty.load_state_dict(state["novelty"])
    _load_workers(trainer, state["workers"], state["config"], source, records=True)
    trainer.pools = {tuple(node): [world_state_from_dict(s) for s in states] for node, states in state["pools"]}
    trainer.edges = {
        (tuple(node), int(action)): (tuple(nxt), float(rate), float(steps))
        for node, action, nxt, rate, steps in state["edges"]
    }
    trainer.competence = {(tuple(n), int(a)): float(c) for n, a, c in state.get("competence", [])}
    trainer.fruitless = {(tuple(n), int(a)): None if k is None else int(k) for n, a, k in state.get("fruitless", [])}
    if "reached" in state:
        trainer.reached = {(tuple(n), int(a)): (tuple(x), float(r)) for n, a, x, r in state["reached"]}
    else:  # checkpoints from before `reached`: the edges whose latest attempt moved on
        trainer.reached = {k: (nxt, rate) for k, (nxt, rate, _) in trainer.edges.items() if nxt != k[0]}
    trainer.goal_paths = _goal_paths(state)
    trainer.plan_pools = {  # empty when the checkpoint has none
        tuple(h): [world_state_from_dict(s) for s in states] for h, states in state.get("plan_pools", [])
    }
    # empty when the checkpoint has none (the next chained rounds fill it)
    trainer.plan_nodes = {tuple(h): tuple(int(b) for b in node) for h, node in state.get("plan_nodes", [])}
    trainer.plan_tallies = {tuple(p): [float(x) for x in rounds] for p, rounds in state.get("plan_tallies", [])}
    chosen = state.get("chosen_plan")
    trainer.chosen_plan = None if chosen is None else tuple(chosen)
    trainer.rng.bit_generator.state = state["rng"]
    torch.set_rng_state(state["torch_rng"])
    return trainer


def init_trainer_from(state: dict[str, Any], config: HRLConfig, source: str = "checkpoint") -> HRLTrainer:
    """A new run's trainer for `config` (e.g. another backend) that starts from checkpoint `state`.

    Carried over: the manager (DDQN networks, optimizer, replay, step count, so epsilon stays
    decayed), the novelty counts, each worker's network and optimizer, and the abstract transitions
    the workers achieved (``reached``: which macro-step led from which abstract state to which, a
    property of the scene, so ``--polish`` can follow the plan on the new backend; their success
    rates are re-measured there), and the macro-steps that last brought the target home
    (``goal_paths``). Left empty, since they are measured on one backend: the
    start-state pools, the latest ``edges``, the workers' ``competence``, the ``fruitless`` counts
    and the training records.
    Iteration and env-step counters start at 0.
    Raises ``ValueError`` if `config`'s scene or inputs differ from the checkpoint's.
    """
    check_format(state)
    trained = state["config"]
    wrong = shape_mismatch(trained, {k: getattr(config, k) for k in SHAPE_KEYS})
    if wrong:
        asked = ", ".join(f"{k}={getattr(config, k)}" for k in wrong)
        raise ValueError(f"{source} was trained with {trained_with(trained)} but the new run has {asked}")
    trainer = HRLTrainer(config)
    _load_manager(trainer, state["manager"], trained, source)
    trainer.novelty.load_state_dict(state["novelty"])
    _load_workers(trainer, state["workers"], trained, source, records=False)
    trainer.reached = {(tuple(n), int(a)): (tuple(x), float(r)) for n, a, x, r in state.get("reached", [])}
    trainer.goal_paths = _goal_paths(state)
    return trainer


def merge_config(base: Mapping[str, Any], *layers: Mapping[str, Any]) -> HRLConfig:
    """`HRLConfig` of `base` (a ``to_dict()``) with each layer of field overrides merged in turn
    (nested ``ppo``/``ddqn`` dicts key by key); ``ValueError``/``TypeError`` for unknown fields."""
    data = dict(base)
    for layer in layers:
        data = deep_merge(data, layer)
    return HRLConfig.from_dict(data)
