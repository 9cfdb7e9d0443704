"""Evaluate a trained hierarchy: run the manager's greedy sequence with the learned workers.

Per episode (a fresh seeded layout), the macro-steps of the sequence run in order in a
`ManagerEnv`; a macro-step that fails ends the episode. Reported per macro-step: success rate
among the episodes that reached it, and mean/std primitive steps of its successes.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

from flatland_tools.agents.hierarchy.trainer import HRLConfig, Worker, act_greedy
from flatland_tools.envs import ManagerEnv, WorkerPolicy
from flatland_tools.macro_steps import RELEASE, MacroStep
from flatland_tools.world import World


def subtask_groups(sequence: list[MacroStep]) -> list[list[int]]:
    """Indices of `sequence` grouped into sub-tasks: a release joins the macro-step after it (the
    paper's sub-task 4, "drag the target", starts by letting go of a tool), or the one before it
    when it comes last."""
    groups: list[list[int]] = []
    pending: list[int] = []
    for i, macro in enumerate(sequence):
        pending.append(i)
        if macro.kind != RELEASE:
            groups.append(pending)
            pending = []
    if pending:
        if groups:
            groups[-1].extend(pending)
        else:
            groups.append(pending)
    return groups


class LearnedWorker:
    """A `WorkerPolicy` that runs the learned network of each macro-step on stacked frames."""

    def __init__(self, workers: dict[str, Worker], frame_stack: int, key: Any = None) -> None:
        """`key(macro, abstract state) -> str` finds a macro-step's worker (default: its label)."""
        self.workers = workers
        self.key = key or (lambda step, node: step.label)
        self.frame_stack = frame_stack
        self._frames: deque[np.ndarray] = deque(maxlen=frame_stack)
        self._policy: Any = None

    def begin(self, world: World, step: MacroStep) -> None:
        worker = self.workers.get(self.key(step, world.abstract_state()))
        self._policy = worker.policy() if worker is not None else None
        self._frames.clear()

    def act(self, world: World, step: MacroStep, observe: Any) -> np.ndarray:
        if self._policy is None:
            return np.zeros(world.n_joints)
        obs = observe()
        if "image" in obs:
            if not self._frames:
                self._frames.extend([obs["image"]] * self.frame_stack)
            else:
                self._frames.append(obs["image"])
            obs = {**obs, "image": np.stack(self._frames)}
        return act_greedy(self._policy, obs)


@dataclass
class EvalResult:
    """Outcome of evaluating one sequence over many episodes (steps are control steps of 0.1 s).

    A flat policy's result (`flatland_tools.agents.flat.evaluate_flat`) has an empty sequence and
    empty sub-task lists: overall success and steps only."""

    sequence: list[str]
    episodes: int
    overall_success: float
    subtask_success: list[float] = field(default_factory=list)
    """Per sub-task (see `subtask_groups`): successes / episodes that reached it (NaN if none did)."""
    subtask_steps_mean: list[float] = field(default_factory=list)
    subtask_steps_std: list[float] = field(default_factory=list)
    overall_steps_mean: float = float("nan")
    overall_steps_std: float = float("nan")
    per_episode: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items()}


def manager_env(
    config: HRLConfig,
    worker: WorkerPolicy | None,
    max_macro_steps: int,
    backend: str | None = None,
    camera: str | None = None,
    max_worker_steps: int | None = None,
) -> ManagerEnv:
    """A `ManagerEnv` of `config`'s scene and inputs (backend, camera and worker step cap: `config`'s
    by default)."""
    return ManagerEnv(
        scene=config.scene,
        backend=backend or config.backend,
        inputs=config.inputs,
        camera=camera or config.image_camera(),
        worker=worker,
        max_worker_steps=max_worker_steps or config.worker_max_steps,
        max_macro_steps=max(1, max_macro_steps),
    )


def evaluate_sequence(
    config: HRLConfig,
    sequence: list[MacroStep],
    worker: WorkerPolicy | None,
    episodes: int,
    seed: int = 0,
    backend: str | None = None,
    camera: str | None = None,
    frame_hook_factory: Any = None,
    max_worker_steps: int | None = None,
    progress: str | None = None,
) -> EvalResult:
    """Run `sequence` with `worker` (None: the scripted oracle) on `episodes` seeded layouts; the
    first failed macro-step ends an episode. `progress`: a progress bar of episodes with that title
    (None: quiet)."""
    env = manager_env(config, worker, len(sequence), backend, camera, max_worker_steps)
    index = {m: i for i, m in enumerate(env.macro_steps)}
    groups = subtask_groups(sequence)
    reached = np.zeros(len(groups))
    succeeded = np.zeros(len(groups))
    steps: list[list[int]] = [[] for _ in groups]
    totals, per_episode, wins = [], [], 0
    bar = tqdm(total=episodes, desc=progress, unit="episode", disable=progress is None, leave=False, mininterval=1)
    for ep in range(episodes):
        env.reset(seed=seed + ep)
        if frame_hook_factory is not None:
            env.frame_hook = frame_hook_factory(env, ep)
        record, total, success, failed, blew_up = [], 0, False, False, False
        for g, members in enumerate(groups):
            reached[g] += 1
            taken = 0
            for i in members:
                _, _, terminated, truncated, info = env.step(index[sequence[i]])
                blew_up = "physics_error" in info  # the episode fails there
                taken += info["primitive_steps"]
                record.append(
                    {
                        "macro_step": sequence[i].label,
                        "success": info["macro_success"],
                        "steps": info["primitive_steps"],
                    }
                )
                if not info["macro_success"]:
                    failed = True
                    break
                if terminated:
                    success = True
                    break
                if truncated:  # the episode's step cap: no time left for the rest of the sequence
                    failed = True
                    break
            total += taken
            if failed:
                break
            succeeded[g] += 1
            steps[g].append(taken)
            if success:
                break
        success = not blew_up and (success or env.world.target_in_goal())
        wins += success
        if success:
            totals.append(total)
        per_episode.append({"seed": seed + ep, "success": success, "steps": total, "macro_steps": record})
        bar.update(1)
        bar.set_postfix_str(f"success {wins / (ep + 1):.0%}")
    bar.close()
    env.close()
    rates = np.where(reached > 0, succeeded / np.maximum(reached, 1), np.nan)
    return EvalResult(
        sequence=[" + ".join(sequence[i].label for i in members) for members in groups],
        episodes=episodes,
        overall_success=wins / max(episodes, 1),
        subtask_success=[float(r) for r in rates],
        subtask_steps_mean=[float(np.mean(s)) if s else float("nan") for s in steps],
        subtask_steps_std=[float(np.std(s)) if s else float("nan") for s in steps],
        overall_steps_mean=float(np.mean(totals)) if totals else float("nan"),
        overall_steps_std=float(np.std(totals)) if totals else float("nan"),
        per_episode=per_episode,
    )
