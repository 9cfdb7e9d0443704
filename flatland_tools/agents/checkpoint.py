"""Checkpoints of a hierarchical run: tensors and Python primitives only, so that
``torch.load(weights_only=True)`` reads them; world states are stored as dicts of tensors."""

from __future__ import annotations

from typing import Any

import torch

from flatland_tools.agents.hrl import HRLConfig, HRLTrainer
from flatland_tools.backends import BackendState
from flatland_tools.world import WorldState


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
    return WorldState(backend, frozenset(tuple(p) for p in data["blocked"]))


def trainer_state_dict(trainer: HRLTrainer) -> dict[str, Any]:
    """Everything needed to resume the run exactly where it stopped."""
    return {
        "format": "flatland_tools.hrl/1",
        "config": trainer.config.to_dict(),
        "iteration": trainer.iteration,
        "env_steps": trainer.env_steps,
        "node": list(trainer.node),
        "depth": trainer.depth,
        "manager": trainer.manager.state_dict(),
        "novelty": trainer.novelty.state_dict(),
        "workers": {
            label: {
                "net": w.net.state_dict(),
                "optimizer": w.optimizer.state_dict(),
                "steps": w.steps,
                "rewards": list(w.rewards),
                "success": list(w.success),
            }
            for label, w in trainer.workers.items()
        },
        "pools": [[list(node), [world_state_to_dict(s) for s in states]] for node, states in trainer.pools.items()],
        "competence": [[list(node), action, c] for (node, action), c in trainer.competence.items()],
        "edges": [
            [list(node), action, list(nxt), rate, steps] for (node, action), (nxt, rate, steps) in trainer.edges.items()
        ],
        "rng": trainer.rng.bit_generator.state,
        "torch_rng": torch.get_rng_state(),
    }


def load_trainer(state: dict[str, Any]) -> HRLTrainer:
    """Rebuild an `HRLTrainer` from `trainer_state_dict` output."""
    if state.get("format") != "flatland_tools.hrl/1":
        raise ValueError(f"not a flatland_tools HRL checkpoint (format {state.get('format')!r})")
    trainer = HRLTrainer(HRLConfig.from_dict(state["config"]))
    trainer.iteration = int(state["iteration"])
    trainer.env_steps = int(state["env_steps"])
    trainer.node = tuple(state["node"])
    trainer.depth = int(state["depth"])
    trainer.manager.load_state_dict(state["manager"])
    trainer.novelty.load_state_dict(state["novelty"])
    labels = {m.label: m for m in trainer.macro_steps}
    for label, data in state["workers"].items():
        if label not in labels:
            raise ValueError(f"checkpoint has a worker for {label!r}, which this scene does not have")
        worker = trainer.worker(labels[label])
        worker.net.load_state_dict(data["net"])
        worker.optimizer.load_state_dict(data["optimizer"])
        worker.steps, worker.rewards, worker.success = int(data["steps"]), list(data["rewards"]), list(data["success"])
    trainer.pools = {tuple(node): [world_state_from_dict(s) for s in states] for node, states in state["pools"]}
    trainer.edges = {
        (tuple(node), int(action)): (tuple(nxt), float(rate), float(steps))
        for node, action, nxt, rate, steps in state["edges"]
    }
    trainer.competence = {(tuple(n), int(a)): float(c) for n, a, c in state.get("competence", [])}
    trainer.rng.bit_generator.state = state["rng"]
    torch.set_rng_state(state["torch_rng"])
    return trainer
