"""The paper's hierarchical loop: a Double-DQN manager proposes macro-steps, PPO workers learn them.

One iteration (Algorithm 2 with Algorithm 1 inside):

1. The manager sees the abstract state of its current node (connection status + target-in-goal)
   and picks a macro-step (epsilon-greedy DDQN).
2. The worker for that macro-step (one network per macro-step, as in the paper: each macro-step
   has its own observation-to-action mapping and start-state distribution, so sharing one
   network would make every new macro-step disturb the learned ones) is trained with PPO for
   ``worker_steps`` steps from the node's k saved start states.
3. The worker is run k times from those start states. If it succeeds often enough, the abstract
   state reached is the next node, and its successful end states join that node's start states
   (a pool of the latest ``pool_size``, so that workers see more than k layouts).
4. The manager is rewarded with the novelty of the node reached (+ the goal reward) and learns,
   with the SMDP discount over the primitive steps taken.

Nothing here knows which sequence builds the T: every macro-step derived from the scene is open
to the manager at every node, except (with ``mask_macro_steps``) those that cannot change the
abstract state there, by rules that hold for any scene: a pair that can only touch, never weld
(two points on one rigid body, two hands, a point and the target), a pair the magnet rule forbids
at that node (a magnet already holds a partner), or a macro-step that already holds in every
start state of the node (a release with an empty hand, a weld that exists); and, with
``mask_uncarried_pairs``, a pair of two points that no arm carries (two loose tools).
A worker that already succeeds at a node, wherever it learned (``skip_training_above``), is run
there, not trained.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np
import torch

from flatland_tools.agents.buffers import obs_to_tensor
from flatland_tools.agents.curiosity import NoveltyBonus
from flatland_tools.agents.ddqn import DDQNAgent, DDQNConfig
from flatland_tools.agents.masks import holds_in_all, macro_step_mask
from flatland_tools.agents.networks import MLPActorCritic, WorkerNet
from flatland_tools.agents.planning import most_reliable_path
from flatland_tools.agents.ppo import PPOConfig, make_vec_env, train_ppo
from flatland_tools.envs import FrameStackImage, SubtaskEnv
from flatland_tools.world import GOAL, RELEASE, MacroStep, World, WorldState

Node = tuple[int, ...]


@dataclass
class HRLConfig:
    """Everything a run needs; every number is a field (saved as ``config.json`` in the run)."""

    scene: str = "paper_t_tool"
    backend: str = "pymunk"
    inputs: str = "vision+proprio"
    seed: int = 0
    iterations: int = 200
    """Manager decisions (each trains and runs one worker)."""
    worker_steps: int = 8192
    """PPO environment steps per training chunk."""
    max_chunks: int = 1
    """Training chunks a decision may spend on its worker: training goes on while the worker's mean
    training return keeps rising (and it has not reached `success_threshold`), stops after two
    chunks without a rise. 1 = the paper's fixed budget per decision."""
    worker_max_steps: int = 300
    """Step cap of one sub-task episode (control steps of 0.1 s)."""
    k_start_states: int = 5
    pool_size: int = 40
    """Start states kept per node (the latest successful end states of the macro-steps into it)."""
    success_threshold: float = 0.6
    """Fraction of the k worker runs that must succeed for the manager to move to the new node."""
    max_depth: int = 6
    """Macro-steps per manager episode."""
    novelty_scale: float = 1.0
    novelty_mode: str = "first_visit"
    """``first_visit`` (the paper's "new state" reward) or ``inverse_sqrt`` (1/sqrt(visits))."""
    goal_reward: float = 10.0
    mask_macro_steps: bool = True
    """Hide the macro-steps that cannot change anything at a node (see the module docstring)."""
    mask_uncarried_pairs: bool = True
    """Also hide pairs of two points that no arm carries (two loose tools): a worker moves things
    with its arms, so it could only push one loose tool onto another."""
    skip_training_above: float = 0.8
    """An existing worker is first run k times at the node; if it succeeds at least this often it is
    not trained there (its PPO budget goes to the macro-steps still being learned)."""
    node_specific_goal_workers: bool = False
    """One target-to-goal worker per abstract state (the tool built there) instead of one for all:
    dragging with a T and with an L are different skills, and training one network at every node
    would make each tool's practice disturb the others'."""
    goal_approach_scale: float = 5.0
    """Worker reward per metre the nearest tool magnet gains on the target in the target-to-goal
    macro-step (0 = the paper's reward, which pays only once the target moves)."""
    progress_scale: float = 2.0
    """Manager bonus per unit rise of a worker's competence at a node (learning progress); competence
    is the mean over the k runs of 1 for a success, else the fraction of the distance closed."""
    decision_cost: float = 0.1
    """Manager reward paid for every decision: repeated failures and loops look worse than
    untried macro-steps (whose Q-values start near 0), so the manager keeps exploring."""
    restart_from_known: float = 0.5
    """Probability that a manager episode starts at a discovered node (from its saved start states)
    instead of the initial one, picked with weight 1/sqrt(visits) (Go-Explore style)."""
    frame_stack: int = 4
    eval_episodes: int = 100
    torch_threads: int = 1
    """torch threads while training (one is much faster than two on a shared 2-core machine)."""
    ppo: PPOConfig = field(default_factory=lambda: PPOConfig(anneal_lr=False, ent_coef=0.0))
    ddqn: DDQNConfig = field(default_factory=lambda: DDQNConfig(gamma=0.999, eps_decay_steps=150))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> HRLConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown config field(s) {unknown}; valid fields are {sorted(known)}")
        data = dict(data)
        ppo = PPOConfig(**data.pop("ppo", {}))
        ddqn_data = dict(data.pop("ddqn", {}))
        if "adam_betas" in ddqn_data:
            ddqn_data["adam_betas"] = tuple(ddqn_data["adam_betas"])
        return cls(**data, ppo=ppo, ddqn=DDQNConfig(**ddqn_data))


_PPO_8_ENVS = {"num_envs": 8, "num_steps": 128, "minibatch_size": 256, "update_epochs": 4, "anneal_lr": False}

PROFILES: dict[str, dict[str, Any]] = {
    # seconds: CI and the smoke test
    "smoke": {
        "iterations": 6,
        "worker_steps": 1024,
        "worker_max_steps": 60,
        "k_start_states": 3,
        "eval_episodes": 3,
        "ppo": {"num_envs": 4, "num_steps": 64, "minibatch_size": 128, "update_epochs": 2, "anneal_lr": False},
        "ddqn": {"gamma": 0.999, "eps_decay_steps": 4},
    },
    # ~52-70 s a decision with pixels on 2 CPU cores (about 2 hours); 8-20 min with inputs="state"
    "quick": {
        "iterations": 120,
        "worker_steps": 8192,
        "max_chunks": 4,
        "node_specific_goal_workers": True,
        "eval_episodes": 20,
        "ppo": _PPO_8_ENVS,
        "ddqn": {"gamma": 0.999, "eps_decay_steps": 90},
    },
    # the full budget
    "paper": {
        "iterations": 600,
        "worker_steps": 32768,
        "max_chunks": 4,
        "node_specific_goal_workers": True,
        "eval_episodes": 100,
        "ppo": _PPO_8_ENVS,
        "ddqn": {"gamma": 0.999, "eps_decay_steps": 450},
    },
}


def profile_config(profile: str, **overrides: Any) -> HRLConfig:
    """The `HRLConfig` of a named profile (``smoke``, ``quick``, ``paper``) with field overrides."""
    if profile not in PROFILES:
        raise ValueError(f"unknown profile {profile!r}; valid profiles are {sorted(PROFILES)}")
    data = _deep_merge(HRLConfig().to_dict(), PROFILES[profile])
    return HRLConfig.from_dict(_deep_merge(data, overrides))


def _deep_merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in extra.items():
        out[key] = _deep_merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


# -- workers ------------------------------------------------------------------------------------


def make_subtask_env(config: HRLConfig, macro: MacroStep, pool: list[WorldState] | None) -> Any:
    """The worker's environment: `SubtaskEnv` (+ frame stack for images)."""
    env = SubtaskEnv(
        scene=config.scene,
        backend=config.backend,
        inputs=config.inputs,
        macro_step=macro,
        start_states=pool,
        max_steps=config.worker_max_steps,
        approach_scale=config.goal_approach_scale,
    )
    return FrameStackImage(env, config.frame_stack) if config.inputs != "state" else env


def make_worker_net(config: HRLConfig, env: Any) -> torch.nn.Module:
    """The paper's network for pixels (vision or vision+proprio); an MLP for the ``state`` input."""
    if config.inputs == "state":
        return MLPActorCritic(env.observation_space["state"].shape[0], env.action_space.shape[0], hidden=128)
    return WorkerNet.from_spaces(env.observation_space, env.action_space)


class StateKeyPolicy(torch.nn.Module):
    """Adapts an MLP actor-critic to the ``Dict({"state": ...})`` observations of ``inputs="state"``."""

    def __init__(self, net: MLPActorCritic) -> None:
        super().__init__()
        self.net = net

    def get_value(self, obs: Any) -> torch.Tensor:
        return self.net.get_value(obs["state"])

    def get_action_and_value(self, obs: Any, action: Any = None, **kwargs: Any) -> Any:
        return self.net.get_action_and_value(obs["state"], action, **kwargs)


@dataclass
class Worker:
    """One macro-step's policy, its optimizer, and its training record."""

    macro: MacroStep
    net: torch.nn.Module
    optimizer: torch.optim.Optimizer
    steps: int = 0
    rewards: list[float] = field(default_factory=list)
    """Mean episode return of each training chunk (for the Fig. 4 curves)."""
    success: list[float] = field(default_factory=list)

    def policy(self) -> torch.nn.Module:
        return StateKeyPolicy(self.net) if isinstance(self.net, MLPActorCritic) else self.net


def act_greedy(policy: torch.nn.Module, obs: dict[str, np.ndarray]) -> np.ndarray:
    """The policy's mean action for one observation, clipped to [-1, 1]."""
    with torch.no_grad():
        batch = {k: v.unsqueeze(0) for k, v in obs_to_tensor(obs, torch.device("cpu")).items()}
        action, *_ = policy.get_action_and_value(batch, deterministic=True)
    return np.clip(action[0].numpy(), -1.0, 1.0)


def run_worker(
    config: HRLConfig, worker: Worker | None, macro: MacroStep, pool: list[WorldState] | None, seed: int
) -> list[tuple[bool, int, WorldState, Node, float]]:
    """Run the worker greedily k times (release macro-steps need no worker).

    Returns (success, steps, end state, end abstract state, closeness) per run, where closeness is
    1 on success, else the fraction of the macro-step's starting distance the worker closed.
    """
    env = make_subtask_env(config, macro, pool)
    results = []
    for i in range(config.k_start_states):
        obs, info = env.reset(seed=seed + i)
        start_distance = info["distance"]
        done, steps = False, 0
        while not done:
            action = (
                np.zeros(env.action_space.shape, np.float32) if worker is None else act_greedy(worker.policy(), obs)
            )
            obs, _, terminated, truncated, info = env.step(action)
            steps += 1
            done = terminated or truncated
        world: World = env.unwrapped.world
        success = bool(info["is_success"])
        closed = 1.0 - info["distance"] / start_distance if start_distance > 0 else 0.0
        closeness = 1.0 if success else float(np.clip(closed, 0.0, 1.0))
        results.append((success, steps, world.get_state(), world.abstract_state(), closeness))
    env.close()
    return results


# -- the loop -----------------------------------------------------------------------------------


class HRLTrainer:
    """State of a hierarchical run: manager, workers, novelty, start-state pools, discovered edges."""

    def __init__(self, config: HRLConfig) -> None:
        self.config = config
        torch.set_num_threads(max(1, config.torch_threads))
        torch.manual_seed(config.seed)
        probe = World(_resolve(config.scene), config.backend)
        self.macro_steps = probe.macro_steps
        self.root: Node = probe.abstract_state()
        probe.close()
        config.ddqn.seed = config.seed
        self.manager = DDQNAgent(len(self.root), len(self.macro_steps), config.ddqn)
        self.novelty = NoveltyBonus(config.novelty_scale, config.novelty_mode)
        self.novelty(self.root)
        self.workers: dict[str, Worker] = {}
        self.pools: dict[Node, list[WorldState]] = {}
        self.edges: dict[tuple[Node, int], tuple[Node, float, float]] = {}
        """(node, macro index) -> (next node, success rate, mean steps) of the latest attempt."""
        self.competence: dict[tuple[Node, int], float] = {}
        self.reached: dict[tuple[Node, int], tuple[Node, float]] = {}
        """(node, macro index) -> (the node it led to when it worked, latest success rate there)."""
        self._masks: dict[Node, np.ndarray] = {}
        self.node = self.root
        self.depth = 0
        self.iteration = 0
        self.env_steps = 0
        self.rng = np.random.default_rng(config.seed)

    def worker_key(self, macro: MacroStep, node: Node | None) -> str:
        """The key of `macro`'s worker in `workers`: its label, plus ``" @ <node bits>"`` for a
        target-to-goal worker when `node_specific_goal_workers` is set."""
        if self.config.node_specific_goal_workers and macro.kind == GOAL and node is not None:
            return f"{macro.label} @ {''.join(map(str, node))}"
        return macro.label

    def worker(self, macro: MacroStep, node: Node | None = None) -> Worker:
        """`macro`'s worker (for `node`, see `worker_key`), created on first use."""
        key = self.worker_key(macro, node)
        if key not in self.workers:
            env = make_subtask_env(self.config, macro, None)
            net = make_worker_net(self.config, env)
            env.close()
            cfg = self.config.ppo
            optimizer = torch.optim.Adam(net.parameters(), lr=cfg.learning_rate, eps=cfg.adam_eps)
            self.workers[key] = Worker(macro, net, optimizer)
        return self.workers[key]

    def train_worker(self, worker: Worker, pool: list[WorldState] | None) -> dict[str, Any]:
        cfg = self.config
        envs = make_vec_env(lambda: make_subtask_env(cfg, worker.macro, pool), cfg.ppo.num_envs)
        ppo_cfg = PPOConfig(**{**cfg.ppo.to_dict(), "seed": int(self.rng.integers(2**31))})
        stats = train_ppo(envs, worker.policy(), ppo_cfg, cfg.worker_steps, optimizer=worker.optimizer)
        envs.close()
        worker.steps += stats["global_step"]
        self.env_steps += stats["global_step"]
        returns, success = stats["episode_returns"], stats["episode_success"]
        worker.rewards.append(float(np.mean(returns)) if returns else math.nan)
        worker.success.append(float(np.mean(success)) if success else math.nan)
        return stats

    def train_worker_while_improving(self, worker: Worker, pool: list[WorldState] | None) -> int:
        """Up to `max_chunks` chunks of `train_worker` (see `HRLConfig.max_chunks`); returns chunks run."""
        cfg = self.config
        best, stale = -math.inf, 0
        for chunk in range(1, max(1, cfg.max_chunks) + 1):
            self.train_worker(worker, pool)
            mean_return, success = worker.rewards[-1], worker.success[-1]
            if not math.isnan(success) and success >= cfg.success_threshold:
                return chunk
            margin = max(0.1, 0.05 * abs(best)) if math.isfinite(best) else 0.0
            if not math.isnan(mean_return) and mean_return > best + margin:
                best, stale = mean_return, 0
            else:
                stale += 1
            if stale >= 2:
                return chunk
        return max(1, cfg.max_chunks)

    def step(self, action: int | None = None, practice: bool = False) -> dict[str, Any]:
        """One manager decision (`action`: a forced one instead of the manager's; `practice`: train
        the worker even if it already succeeds here); returns the iteration's metrics."""
        cfg = self.config
        obs = np.asarray(self.node, np.float32)
        if action is None:
            action = self.manager.act(obs, mask=self.allowed(self.node))
        macro = self.macro_steps[action]
        pool = self.pools.get(self.node)
        worker = self.workers.get(self.worker_key(macro, self.node))
        runs = None
        if (worker is not None and not practice) or macro.kind == RELEASE:
            # a worker learned elsewhere (or earlier) is tried before it is trained here
            runs = run_worker(cfg, worker, macro, pool, seed=int(self.rng.integers(2**31)))
            self.env_steps += sum(r[1] for r in runs)
            if macro.kind != RELEASE and np.mean([r[0] for r in runs]) < cfg.skip_training_above:
                runs = None
        if runs is None:
            if not self._already_done(macro, pool):
                worker = self.worker(macro, self.node)
                self.train_worker_while_improving(worker, pool)
            runs = run_worker(cfg, worker, macro, pool, seed=int(self.rng.integers(2**31)))
            self.env_steps += sum(r[1] for r in runs)
        successes = [r for r in runs if r[0]]
        rate = len(successes) / len(runs)
        steps = float(np.mean([r[1] for r in successes])) if successes else float(cfg.worker_max_steps)
        next_node = self.node
        if rate >= cfg.success_threshold:
            ends: dict[Node, list[WorldState]] = {}
            for _, _, state, node, _ in successes:
                ends.setdefault(node, []).append(state)
            next_node = max(ends, key=lambda n: len(ends[n]))
            if next_node not in (self.node, self.root):  # the root always starts from fresh layouts
                kept = self.pools.setdefault(next_node, [])
                kept.extend(ends[next_node])
                del kept[: -cfg.pool_size]
        goal = bool(next_node[-1])
        moved = next_node != self.node  # staying put (a failed macro-step) earns no novelty
        # learning progress: how much closer (on average) the worker now gets than last time here
        competence = float(np.mean([r[4] for r in runs]))
        previous = self.competence.get((self.node, action))
        progress = max(0.0, competence - previous) if previous is not None else 0.0
        self.competence[(self.node, action)] = competence
        reward = (self.novelty(next_node) if moved else 0.0) + (cfg.goal_reward if goal else 0.0)
        reward += cfg.progress_scale * progress if macro.kind != RELEASE else 0.0
        reward -= cfg.decision_cost
        self.edges[(self.node, action)] = (next_node, rate, steps)
        if moved:
            self.reached[(self.node, action)] = (next_node, rate)
        elif (self.node, action) in self.reached:  # keep where it led, note how reliable it is now
            self.reached[(self.node, action)] = (self.reached[(self.node, action)][0], rate)
        self.manager.observe(
            obs, action, reward, np.asarray(next_node, np.float32), goal, max(1, round(steps)), self.allowed(next_node)
        )
        self.iteration += 1
        self.depth += 1
        metrics = {
            "iteration": self.iteration,
            "env_steps": self.env_steps,
            "node": "".join(map(str, self.node)),
            "macro_step": macro.label,
            "depth": self.depth,
            "worker_success": rate,
            "worker_steps": steps,
            "reward": reward,
            "novel_states": len(self.novelty),
            "epsilon": self.manager.epsilon(),
            "goal": goal,
        }
        self.node = next_node
        if goal or self.depth >= cfg.max_depth:
            self.node, self.depth = self._episode_start(), 0
        return metrics

    def _episode_start(self) -> Node:
        """The initial node, or (with probability `restart_from_known`) a discovered one."""
        known = [n for n in self.pools if not n[-1]]
        if not known or self.rng.random() >= self.config.restart_from_known:
            return self.root
        weights = np.array([1.0 / math.sqrt(1 + self.novelty.count(n)) for n in known])
        return known[int(self.rng.choice(len(known), p=weights / weights.sum()))]

    def allowed(self, node: Node) -> np.ndarray:
        """Bool ``(n_macro_steps,)``: the macro-steps the manager may pick at `node` (computed on the
        node's first visit from its start states, or from a fresh layout at the root)."""
        if node not in self._masks:
            mask = np.ones(len(self.macro_steps), dtype=bool)
            if self.config.mask_macro_steps:
                world = World(_resolve(self.config.scene), self.config.backend)
                try:
                    states = self.pools.get(node)
                    if not states:
                        world.reset(np.random.default_rng(self.config.seed))
                        states = [world.get_state()]
                    mask = macro_step_mask(world, self.macro_steps, states, self.config.mask_uncarried_pairs)
                finally:
                    world.close()
            self._masks[node] = mask
        return self._masks[node]

    def _already_done(self, macro: MacroStep, pool: list[WorldState] | None) -> bool:
        """Whether `macro` holds in every start state of the node (nothing to learn there)."""
        if pool is None:
            return False
        world = World(_resolve(self.config.scene), self.config.backend)
        try:
            return holds_in_all(world, macro, pool)
        finally:
            world.close()

    def planned_sequence(self) -> list[MacroStep] | None:
        """The most reliable path from the root to a goal node through the transitions the workers
        achieved (`reached`; cost ``-log(success rate)`` per macro-step), or None if no goal node
        has been reached. A plan over the agent's own discovered model, not over the true one."""
        path = most_reliable_path(self.reached, self.root)
        return None if path is None else [self.macro_steps[a] for a in path]

    def sequence(self) -> list[MacroStep]:
        """The sequence to run: the planned one if a goal was reached, else the manager's greedy one."""
        return self.planned_sequence() or self.greedy_sequence()

    def polish(self, rounds: int, callback: Callable[[dict[str, Any]], None] | None = None) -> None:
        """Follow the planned sequence from the root `rounds` times with forced decisions: every
        worker along it practises there (at least one training chunk), and each node's start
        states are refreshed with the end states of the plan's own path."""
        for _ in range(rounds):
            plan = self.planned_sequence()
            if plan is None:
                return
            self.node, self.depth = self.root, 0
            for macro in plan:
                metrics = self.step(action=self.macro_steps.index(macro), practice=True)
                if callback is not None:
                    callback(metrics)
                if metrics["worker_success"] < self.config.success_threshold or metrics["goal"]:
                    break
            self.node, self.depth = self.root, 0

    def greedy_sequence(self) -> list[MacroStep]:
        """The manager's greedy plan from the root, following the transitions it has seen."""
        node, plan, seen = self.root, [], set()
        for _ in range(self.config.max_depth):
            q = self.manager.q_values(np.asarray(node, np.float32))
            action = int(q.masked_fill(~torch.as_tensor(self.allowed(node)), float("-inf")).argmax())
            plan.append(self.macro_steps[action])
            edge = self.edges.get((node, action))
            if edge is None or edge[0] == node or (node, action) in seen:
                break
            seen.add((node, action))
            node = edge[0]
            if node[-1]:
                break
        return plan

    def train(self, until: int, callback: Callable[[dict[str, Any]], None] | None = None) -> None:
        """Run manager decisions until `until` iterations in total."""
        while self.iteration < until:
            metrics = self.step()
            if callback is not None:
                callback(metrics)


def _resolve(scene: str) -> Any:
    from flatland_tools.spec import resolve_scene

    return resolve_scene(scene)
