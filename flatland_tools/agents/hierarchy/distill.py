"""Teacher-student distillation: pixel workers learn to imitate state-input workers (DAgger).

A hierarchy trained with ``inputs="state"`` runs ~15x faster than one trained from pixels, because
its workers are small MLPs on salient positions. Its learned workers then serve as teachers for
pixel workers (the paper's network, ``vision+proprio`` or ``vision``): the student acts, the
teacher labels every state the student visits with its own greedy action, and the student is
trained by regression on everything labelled so far (DAgger, Ross et al. 2011). In the first
round the teacher's action is executed with probability ``beta`` so the student sees the states
of successful runs before it can reach them itself.

DAgger can go on from an earlier distilled run (`distill_trainer(..., students=...)`), and then also
from where that run's own students leave the world (`DistillConfig.own_episodes`, see
`own_start_states`): in evaluation a student's macro-step starts from the previous *student's* end
states, which the teacher's start states only approximate.

Nothing here is scripted: the teacher is the learned state-input hierarchy, and the manager (its
macro-step sequence, Q-values, discovered nodes and start states) is carried over unchanged.

Devices: the students, their labelled data and their training live on the students' device
(`HRLConfig.device`); the teacher labels on its own device. Per env step, one batch of student
observations goes to the device, and the student's and the teacher's actions come back once each
for the envs; the labels themselves stay on the device.
"""

from __future__ import annotations

import copy
import multiprocessing
import os
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from flatland_tools.agents.buffers import LabelledBuffer, obs_to_tensor
from flatland_tools.agents.devices import module_device, resolve_device, to_cpu
from flatland_tools.agents.hierarchy.plan_places import sequence_nodes
from flatland_tools.agents.hierarchy.trainer import HRLConfig, HRLTrainer, Node, Worker, make_subtask_env
from flatland_tools.agents.processes import exit_with_parent
from flatland_tools.envs.observation import Observer
from flatland_tools.macro_steps import RELEASE, MacroStep
from flatland_tools.spec.layout_ranges import TRAINING
from flatland_tools.world import WorldState


@dataclass
class DistillConfig:
    """DAgger settings (per macro-step of the teacher's greedy sequence)."""

    rounds: int = 5
    steps_per_round: int = 2048
    """Student-driven environment steps labelled by the teacher per round."""
    num_envs: int = 8
    epochs: int = 2
    """Training after each round, in units of one round's labels: ``epochs * steps_per_round``
    samples drawn from the aggregated data set (so a round costs the same however much is kept)."""
    minibatch_size: int = 128
    learning_rate: float = 3e-4
    buffer_size: int = 24_000
    """Labelled samples kept per macro-step (oldest dropped first); ~84 KB each for 4 stacked 84x84 frames."""
    beta: float = 0.5
    """Probability of executing the teacher's action in the first round (0 afterwards)."""
    seed: int = 0
    processes: int = 1
    """Macro-steps distilled at once, each in its own process (one per CPU core is the most useful)."""
    own_episodes: int = 0
    """With earlier students: episodes of their own sequence from fresh layouts whose states at each
    node join the teacher's start states there (the states the students' next macro-step meets)."""
    final_epochs: int = 0
    """Passes over the whole aggregated data set after the last round, with the learning rate
    falling linearly to 0 over them (0: none)."""
    stop_success: float = 1.0
    """A macro-step's rounds end early once two rounds in a row after the first, with the student
    acting alone, had at least this fraction of successful episodes (above 1: never)."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def imitation_loss(student_mean: torch.Tensor, teacher_action: torch.Tensor) -> torch.Tensor:
    """Mean squared error between the student's action mean (B, A) and the teacher's action (B, A)."""
    return F.mse_loss(student_mean, teacher_action)


def distill_worker(
    config: HRLConfig,
    macro: MacroStep,
    pool: list[WorldState] | None,
    teacher: torch.nn.Module,
    student: Worker,
    dcfg: DistillConfig,
) -> dict[str, Any]:
    """DAgger for one macro-step: `student` (pixels) imitates `teacher` (a state-input policy).

    Returns per-round ``success`` (the fraction of the episodes that ended in the round that
    succeeded; in the first round the teacher may act, and only episodes shorter than the round end)
    and ``loss`` (mean imitation loss), plus ``env_steps`` and ``time_s``; with `final_epochs`,
    also ``final_loss``, the mean loss of each final pass.
    """
    rng = np.random.default_rng(dcfg.seed)
    generator = torch.Generator().manual_seed(dcfg.seed)
    device = module_device(student.net)
    envs = [make_subtask_env(config, macro, pool) for _ in range(dcfg.num_envs)]
    teachers_view = [Observer(env.unwrapped.world, "state") for env in envs]
    obs = [env.reset(seed=TRAINING.draw(rng))[0] for env in envs]
    data = LabelledBuffer(dcfg.buffer_size, device)
    optimizer = torch.optim.Adam(student.net.parameters(), lr=dcfg.learning_rate)
    history: dict[str, Any] = {"success": [], "loss": [], "env_steps": 0}
    start = time.perf_counter()
    total = dcfg.rounds * (dcfg.steps_per_round // dcfg.num_envs) * dcfg.num_envs
    bar = tqdm(total=total, desc=f"DAgger {macro.label}", unit="label", leave=False, mininterval=1)
    for round_index in range(dcfg.rounds):
        if _mastered(history["success"], dcfg.stop_success):
            break
        beta = dcfg.beta if round_index == 0 else 0.0
        finished: list[bool] = []
        for _ in range(dcfg.steps_per_round // dcfg.num_envs):
            batch = _stack(obs, device)
            own_t = _act_batch(student.policy(), batch)
            labels_t = _teacher_labels(teacher, teachers_view)
            data.add_batch(batch, labels_t)
            own, labels = own_t.cpu().numpy(), labels_t.cpu().numpy()
            for i, env in enumerate(envs):
                label = labels[i]
                action = label if rng.random() < beta else own[i]
                obs[i], _, terminated, truncated, info = env.step(action)
                if terminated or truncated:
                    finished.append(bool(info["is_success"]))
                    obs[i] = env.reset(seed=TRAINING.draw(rng))[0]
        history["env_steps"] += (dcfg.steps_per_round // dcfg.num_envs) * dcfg.num_envs
        bar.update((dcfg.steps_per_round // dcfg.num_envs) * dcfg.num_envs)
        samples = dcfg.epochs * dcfg.steps_per_round
        losses = [_fit_epoch(student.net, data, optimizer, dcfg.minibatch_size, generator, samples)]
        history["success"].append(float(np.mean(finished)) if finished else float("nan"))
        history["loss"].append(float(np.mean(losses)))
        bar.set_postfix_str(
            f"round {round_index + 1} success {history['success'][-1]:.0%} loss {history['loss'][-1]:.4f}"
        )
    bar.close()
    for env in envs:
        env.close()
    if dcfg.final_epochs > 0:
        history["final_loss"] = []
        for epoch in range(dcfg.final_epochs):
            for group in optimizer.param_groups:
                group["lr"] = dcfg.learning_rate * (1.0 - epoch / dcfg.final_epochs)
            history["final_loss"].append(_fit_epoch(student.net, data, optimizer, dcfg.minibatch_size, generator))
    history["time_s"] = time.perf_counter() - start
    return history


def _mastered(success: list[float], stop_success: float) -> bool:
    """Whether the last two rounds after the first both reached `stop_success`.

    The first round never counts: it may mix in the teacher's actions (`DistillConfig.beta`), and it
    counts only the episodes that end within its ``steps_per_round / num_envs`` steps."""
    later = success[1:]
    return len(later) >= 2 and all(s >= stop_success for s in later[-2:])


def _fit_epoch(
    net: torch.nn.Module,
    data: LabelledBuffer,
    optimizer: torch.optim.Optimizer,
    batch_size: int,
    generator: torch.Generator,
    samples: int | None = None,
) -> float:
    """Imitation-loss minibatches over `samples` samples of `data` (default: one pass); returns
    their mean loss."""
    losses = []
    for batch_obs, batch_actions in data.minibatches(batch_size, generator, samples):
        mean, _ = net(batch_obs)
        loss = imitation_loss(mean, batch_actions)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        losses.append(loss.detach())
    return float(np.mean(torch.stack(losses).tolist()))  # read back once, not once per minibatch


def _teacher_labels(teacher: torch.nn.Module, views: list[Observer]) -> torch.Tensor:
    """The teacher's greedy actions (N, A) for the N envs' current states, on the teacher's device.
    One forward pass per env (batch 1), so that a label does not depend on the number of envs: a
    batched pass rounds differently in the last bits (~1e-6)."""
    device = module_device(teacher)
    return torch.cat([_act_batch(teacher, _stack([view.observe()], device)) for view in views])


def _stack(observations: list[dict[str, np.ndarray]], device: torch.device) -> dict[str, torch.Tensor]:
    """N observations as one batch of tensors ``(N, ...)`` on `device` (one copy per key)."""
    return obs_to_tensor({k: np.stack([o[k] for o in observations]) for k in observations[0]}, device)


def _act_batch(policy: torch.nn.Module, batch: dict[str, torch.Tensor]) -> torch.Tensor:
    """Greedy actions (N, A), clamped to [-1, 1], for a batch of N observations on the policy's
    device, in one forward pass; left on that device."""
    with torch.no_grad():
        action, *_ = policy.get_action_and_value(batch, deterministic=True)
    return action.clamp(-1.0, 1.0)


def distill_trainer(
    teacher: HRLTrainer,
    inputs: str,
    dcfg: DistillConfig | None = None,
    log: Callable[[str], object] = print,
    students: HRLTrainer | None = None,
) -> tuple[HRLTrainer, dict[str, Any]]:
    """A pixel-input `HRLTrainer` with the teacher's manager and distilled workers.

    Walks the teacher's macro-step sequence (`HRLTrainer.sequence`) from the root; for each macro-step it distils
    the teacher's worker into a pixel network on that node's start states. The network is fresh, or, when
    `students` (an earlier distilled run with the same `inputs`) has a worker for the macro-step, a copy of
    that worker: DAgger goes on from where it stopped, with the student acting from the first round (no beta).
    """
    if teacher.config.inputs != "state":
        raise ValueError(f"the teacher must be trained with inputs='state', got inputs={teacher.config.inputs!r}")
    if inputs == "state":
        raise ValueError("the student needs pixel inputs: 'vision+proprio' or 'vision'")
    if students is not None and students.config.inputs != inputs:
        raise ValueError(f"the students were trained with inputs={students.config.inputs!r}, not {inputs!r}")
    dcfg = dcfg or DistillConfig(seed=teacher.config.seed)
    config = HRLConfig.from_dict({**teacher.config.to_dict(), "inputs": inputs})
    student = HRLTrainer(config)
    student.manager.load_state_dict(teacher.manager.state_dict())
    student.novelty.load_state_dict(teacher.novelty.state_dict())
    student.pools = {node: [s.copy() for s in states] for node, states in teacher.pools.items()}
    student.edges = dict(teacher.edges)
    student.reached = dict(teacher.reached)
    student.goal_paths = {h: list(t) for h, t in teacher.goal_paths.items()}
    student.plan_tallies = {p: list(t) for p, t in teacher.plan_tallies.items()}
    student.plan_pools = {p: [s.copy() for s in states] for p, states in teacher.plan_pools.items()}
    student.chosen_plan = teacher.chosen_plan
    student.competence = dict(teacher.competence)
    student.iteration, student.env_steps = teacher.iteration, teacher.env_steps
    if students is not None:  # the earlier distillation's labelled steps count too
        student.env_steps = max(teacher.env_steps, students.env_steps)
    report: dict[str, Any] = {"config": dcfg.to_dict(), "macro_steps": {}, "continued": []}
    own: dict[Node, list[WorldState]] = {}
    if students is not None and dcfg.own_episodes > 0:
        own = own_start_states(students, dcfg.own_episodes, seed=2_000_000 + 10_000 * dcfg.seed)
        report["own_start_states"] = {"".join(map(str, n)): len(v) for n, v in own.items()}
    jobs: dict[str, tuple[Any, ...]] = {}  # key -> (student worker, teacher policy, start states, settings)
    for index, (macro, node) in enumerate(sequence_nodes(teacher)):
        key = teacher.worker_key(macro, node)
        if macro.kind == RELEASE or key not in teacher.workers:
            continue
        worker = student.worker(macro, node)
        round_config = dcfg
        if students is not None and key in students.workers and key not in jobs:
            _continue_from(worker, students.workers[key])
            round_config = replace(dcfg, beta=0.0)
            report["continued"].append(key)
        pool = _start_states(teacher, node, index, own)
        if key in jobs:  # the plan runs this worker twice (a loop): both places' start states
            earlier = jobs[key][2]
            pool = None if earlier is None or pool is None else [*earlier, *pool]
            round_config = jobs[key][3]
        jobs[key] = (worker, teacher.workers[key].policy(), pool, round_config)
    ordered = [(key, *job) for key, job in jobs.items()]
    for (key, worker, *_), history in zip(ordered, _run_jobs(config, ordered, dcfg.processes), strict=True):
        worker.steps += history["env_steps"]
        worker.success.extend(history["success"])
        worker.rewards.extend([-x for x in history["loss"]])
        student.env_steps += history["env_steps"]
        report["macro_steps"][key] = history
        log(f"distilled {key}: success per round {[round(s, 2) for s in history['success']]}")
    return student, report


def own_start_states(trainer: HRLTrainer, episodes: int, seed: int) -> dict[Node, list[WorldState]]:
    """Run `trainer`'s sequence greedily with its own workers on `episodes` fresh layouts (seeds
    ``seed + i``) and keep, for each abstract state along the sequence, the world states reached there
    (until the first failed macro-step): the start states its next macro-step meets in evaluation.
    A macro-step whose physics blows up fails there (`ManagerEnv` truncates it), as in evaluation."""
    from flatland_tools.agents.hierarchy.evaluate import LearnedWorker, manager_env

    config, sequence = trainer.config, trainer.sequence()
    env = manager_env(config, LearnedWorker(trainer.workers, config.frame_stack, trainer.worker_key), len(sequence))
    index = {m: i for i, m in enumerate(env.macro_steps)}
    states: dict[Node, list[WorldState]] = {}
    for episode in range(episodes):
        env.reset(seed=seed + episode)
        for macro in sequence:
            states.setdefault(env.world.abstract_state(), []).append(env.world.get_state())
            _, _, terminated, truncated, info = env.step(index[macro])
            if not info["macro_success"] or terminated or truncated:
                break
    env.close()
    return states


def _start_states(
    teacher: HRLTrainer, node: Node, index: int, own: dict[Node, list[WorldState]]
) -> list[WorldState] | None:
    """The start states of the macro-step at `index` of the teacher's sequence: fresh layouts at the
    root, else the chained polish states at that place in the plan (`plan_pools`) if any, else the
    node's pool; plus the students' own states at the node (`own_start_states`)."""
    if node == teacher.root:
        return None
    labels = tuple(m.label for m in teacher.sequence()[:index])
    pool = teacher.plan_pools.get(labels) or teacher.pools.get(node)
    if own.get(node):
        pool = [*(pool or []), *own[node]]
    return pool


def _run_jobs(config: HRLConfig, jobs: list[tuple[Any, ...]], processes: int) -> Iterable[dict[str, Any]]:
    """Distil every job, here or in `processes` worker processes; the students are trained in place.

    The jobs are independent (each has its own teacher, start states and seed), so both ways give the
    same networks: a process gets a pickled CPU copy of the student and its teacher, moves them to
    `HRLConfig.device`, and sends back its trained weights on the CPU.
    """
    if processes <= 1 or len(jobs) <= 1:
        return (distill_worker(config, w.macro, pool, teacher, w, dc) for _, w, teacher, pool, dc in jobs)
    context = multiprocessing.get_context("spawn")  # no forked pygame/torch state
    pool_executor = ProcessPoolExecutor(max_workers=min(processes, len(jobs)), mp_context=context)
    try:
        futures = [
            pool_executor.submit(
                _distill_in_process, config, w.macro, pool, _on_cpu(teacher), _on_cpu(w.net), dc, os.getpid()
            )
            for _, w, teacher, pool, dc in jobs
        ]
        results = [future.result() for future in futures]
    except BaseException:  # Ctrl-C, SIGTERM, a failed job: stop the others now instead of waiting for them
        for process in list(getattr(pool_executor, "_processes", {}).values()):
            process.terminate()
        pool_executor.shutdown(wait=False, cancel_futures=True)
        raise
    pool_executor.shutdown()
    histories = []
    for (_, worker, *_), (weights, history) in zip(jobs, results, strict=True):
        worker.net.load_state_dict(weights)
        histories.append(history)
    return histories


def _distill_in_process(
    config: HRLConfig,
    macro: MacroStep,
    pool: list[WorldState] | None,
    teacher: torch.nn.Module,
    net: torch.nn.Module,
    dcfg: DistillConfig,
    parent_pid: int,
) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """`distill_worker` in a worker process: returns the student's trained weights and the history."""
    exit_with_parent(parent_pid)
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    torch.set_num_threads(max(1, config.torch_threads))
    device = resolve_device(config.device)
    net, teacher = net.to(device), teacher.to(device)
    worker = Worker(macro, net, torch.optim.Adam(net.parameters()))
    history = distill_worker(config, macro, pool, teacher, worker, dcfg)
    return to_cpu(worker.net.state_dict()), history


def _on_cpu(module: torch.nn.Module) -> torch.nn.Module:
    """`module` itself if it is on the CPU, else a CPU copy (what a spawned process is sent)."""
    return module if module_device(module).type == "cpu" else copy.deepcopy(module).cpu()


def _continue_from(worker: Worker, earlier: Worker) -> None:
    """Start `worker` from `earlier`'s network and keep its training record."""
    worker.net.load_state_dict(earlier.net.state_dict())
    worker.steps = earlier.steps
    worker.success = list(earlier.success)
    worker.rewards = list(earlier.rewards)
