"""The paper's hierarchical loop: a Double-DQN manager proposes macro-steps, PPO workers learn them.

One iteration (Algorithm 2 with Algorithm 1 inside):

1. The manager sees the abstract state of its current node (connection status + target-in-goal)
   and picks a macro-step (epsilon-greedy DDQN).
2. The worker for that macro-step (one network per macro-step, as in the paper: each macro-step
   has its own observation-to-action mapping and start-state distribution, so sharing one
   network would make every new macro-step disturb the learned ones) is trained with PPO for
   ``worker_steps`` steps from the node's k saved start states.
3. The worker is run k times from those start states (with ``promising_retries``, one that
   succeeds in some but too few of them is trained and run again). If it succeeds often enough,
   the abstract state reached is the next node, and its successful end states join that node's
   start states (a pool of the latest ``pool_size``, so that workers see more than k layouts).
4. The manager is rewarded with the novelty of the node reached (+ the goal reward) and learns,
   with the SMDP discount over the primitive steps taken.

Nothing here knows which sequence builds the T: every macro-step derived from the scene is open
to the manager at every node, except (with ``mask_macro_steps``) those that cannot change the
abstract state there, by rules that hold for any scene: a pair that can only touch, never weld
(two points on one rigid body, two hands, a point and the target), a pair the magnet rule forbids
at that node (a magnet already holds a partner), or a macro-step that already holds in every
start state of the node (a release with an empty hand, a weld that exists); and, with
``mask_uncarried_pairs``, a pair of two points that no arm carries (two loose tools); and, with
``mask_fruitless_after``, a macro-step that failed in every run of that many decisions at the node
and never succeeded there.
A worker that already succeeds at a node, wherever it learned (``skip_training_above``), is run
there, not trained.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from flatland_tools.agents.config import HRLConfig
from flatland_tools.agents.devices import resolve_device
from flatland_tools.agents.hierarchy.plan_following import PlanFollowing
from flatland_tools.agents.hierarchy.workers import (
    StateKeyPolicy,
    Worker,
    act_greedy,
    make_subtask_env,
    make_worker_net,
    run_worker,
)
from flatland_tools.agents.manager.curiosity import NoveltyBonus
from flatland_tools.agents.manager.ddqn import DDQNAgent
from flatland_tools.agents.manager.masks import count_fruitless, holds_in_all, is_fruitless, macro_step_mask
from flatland_tools.agents.manager.planning import Node
from flatland_tools.agents.ppo.overlapped import OverlappedPPO
from flatland_tools.agents.ppo.train import PPOConfig, make_vec_env, train_ppo
from flatland_tools.agents.profiles import PROFILES, profile_config
from flatland_tools.macro_steps import GOAL, RELEASE, MacroStep
from flatland_tools.spec.layout_ranges import TRAINING
from flatland_tools.spec.scene import SceneSpec
from flatland_tools.world import World, WorldState

__all__ = [  # the loop, and (re-exported) what a run is made of
    "PROFILES",
    "HRLConfig",
    "HRLTrainer",
    "Node",
    "StateKeyPolicy",
    "Worker",
    "act_greedy",
    "make_subtask_env",
    "make_worker_net",
    "profile_config",
    "run_worker",
]


# -- the loop -----------------------------------------------------------------------------------


class HRLTrainer(PlanFollowing):
    """State of a hierarchical run: manager, workers, novelty, start-state pools, discovered edges."""

    def __init__(self, config: HRLConfig) -> None:
        self.config = config
        self.device = resolve_device(config.device)
        """Where every network of the run lives (`HRLConfig.device`, resolved; not saved)."""
        torch.set_num_threads(max(1, config.torch_threads))
        torch.manual_seed(config.seed)
        probe = World(_resolve(config.scene), config.backend)
        self.macro_steps = probe.macro_steps
        self.root: Node = probe.abstract_state()
        probe.close()
        config.ddqn.seed = config.seed
        self.manager = DDQNAgent(len(self.root), len(self.macro_steps), config.ddqn, device=self.device)
        self.novelty = NoveltyBonus(config.novelty_scale, config.novelty_mode)
        self.novelty(self.root)
        self.workers: dict[str, Worker] = {}
        self.pools: dict[Node, list[WorldState]] = {}
        self.edges: dict[tuple[Node, int], tuple[Node, float, float]] = {}
        """(node, macro index) -> (next node, success rate, mean steps) of the latest attempt."""
        self.competence: dict[tuple[Node, int], float] = {}
        self.reached: dict[tuple[Node, int], tuple[Node, float]] = {}
        """(node, macro index) -> (the node it led to when it worked, latest success rate there)."""
        self.goal_paths: dict[tuple[str, ...], list[int]] = {}
        """Start-state history of target-to-goal runs -> [successes, runs]: how often the drag
        worked after each way of building the tool (see `goal_history`)."""
        self._masks: dict[Node, np.ndarray] = {}
        self.fruitless: dict[tuple[Node, int], int | None] = {}
        """(node, macro index) -> decisions there in which every run failed; None once a run there
        succeeded (see `count_fruitless`)."""
        self.last_ends: list[WorldState] = []
        self.plan_pools: dict[tuple[str, ...], list[WorldState]] = {}
        """Plan prefix (macro-step labels) -> the latest end states of chained polish runs of that
        prefix from fresh layouts (keyed by the place in the plan, not the node: a plan with a loop
        visits one node twice with the tools in different places)."""
        self.plan_nodes: dict[tuple[str, ...], Node] = {}
        """Plan prefix (macro-step labels) -> the abstract state the latest chained polish round
        that got past that prefix was in there (where most of its runs were; see `loop_cuts`)."""
        self.plan_tallies: dict[tuple[str, ...], list[float]] = {}
        """Plan (macro-step labels) -> the fraction of fresh layouts each of its chained polish
        rounds brought home, in order (see `PlanFollowing.chained_score`)."""
        self.chosen_plan: tuple[str, ...] | None = None
        """The way home the latest validation measured best (labels), which `sequence` follows."""
        self.node = self.root
        self.depth = 0
        self.iteration = 0
        self.env_steps = 0
        self.rng = np.random.default_rng(config.seed)
        self.on_ppo_update: Callable[[str, dict[str, Any], int], None] | None = None
        """Called with (worker key, a PPO update's stats, the chunk's env steps) after every PPO update
        of a worker (progress bars, TensorBoard); not saved in checkpoints."""

    def worker_key(self, macro: MacroStep, node: Node | None) -> str:
        """The key of `macro`'s worker in `workers`: its label, plus ``" @ <node bits>"`` for a
        target-to-goal worker when `node_specific_goal_workers` is set."""
        if self.config.node_specific_goal_workers and macro.kind == GOAL and node is not None:
            return f"{macro.label} @ {''.join(map(str, node))}"
        return macro.label

    def worker(self, macro: MacroStep, node: Node | None = None) -> Worker:
        """`macro`'s worker (for `node`, see `worker_key`), created (untrained) on first use."""
        key = self.worker_key(macro, node)
        if key not in self.workers:
            env = make_subtask_env(self.config, macro, None)
            net = make_worker_net(self.config, env).to(self.device)
            env.close()
            cfg = self.config.ppo
            optimizer = torch.optim.Adam(net.parameters(), lr=cfg.learning_rate, eps=cfg.adam_eps)
            self.workers[key] = Worker(macro, net, optimizer)
        return self.workers[key]

    def train_worker(self, worker: Worker, pool: list[WorldState] | None) -> dict[str, Any]:
        cfg = self.config
        ppo_cfg = PPOConfig(**{**cfg.ppo.to_dict(), "seed": TRAINING.draw(self.rng)})
        env_fn = functools.partial(make_subtask_env, cfg, worker.macro, pool)  # picklable, for OverlappedPPO
        key = next(k for k, w in self.workers.items() if w is worker) if worker in self.workers.values() else ""
        hook = self.on_ppo_update
        callback = None if hook is None else lambda update: hook(key, update, cfg.worker_steps)
        if cfg.overlap_worker_rollouts:
            with OverlappedPPO(env_fn, worker.policy(), ppo_cfg, optimizer=worker.optimizer) as ppo:
                stats = ppo.learn(cfg.worker_steps, callback=callback)
        else:
            envs = make_vec_env(env_fn, cfg.ppo.num_envs)
            stats = train_ppo(envs, worker.policy(), ppo_cfg, cfg.worker_steps, callback, optimizer=worker.optimizer)
            envs.close()
        worker.steps += stats["global_step"]
        self.env_steps += stats["global_step"]
        returns, success = stats["episode_returns"], stats["episode_success"]
        worker.rewards.append(float(np.mean(returns)) if returns else math.nan)
        worker.success.append(float(np.mean(success)) if success else math.nan)
        return stats

    def train_worker_while_improving(self, worker: Worker, pool: list[WorldState] | None) -> int:
        """Up to `max_chunks` chunks of `train_worker` (see `HRLConfig.max_chunks`): training stops at
        `success_threshold` or after two chunks in which neither the mean training return nor the
        training success rate reached a new best; returns chunks run."""
        cfg = self.config
        best, best_success, stale = -math.inf, 0.0, 0
        for chunk in range(1, max(1, cfg.max_chunks) + 1):
            self.train_worker(worker, pool)
            mean_return, success = worker.rewards[-1], worker.success[-1]
            if not math.isnan(success) and success >= cfg.success_threshold:
                return chunk
            margin = max(0.1, 0.05 * abs(best)) if math.isfinite(best) else 0.0
            rising_return = not math.isnan(mean_return) and mean_return > best + margin
            # a rare success (a drag that works 1 time in 30) is progress the return can hide
            rising_success = not math.isnan(success) and success > best_success
            best = mean_return if rising_return else best
            best_success = success if rising_success else best_success
            stale = 0 if rising_return or rising_success else stale + 1
            if stale >= 2:
                return chunk
        return max(1, cfg.max_chunks)

    def step(
        self,
        action: int | None = None,
        practice: bool = False,
        max_depth: int | None = None,
        starts: list[WorldState] | None = None,
        train_from: list[WorldState] | None = None,
    ) -> dict[str, Any]:
        """One manager decision (`action`: a forced one instead of the manager's; `practice`: train
        the worker even if it already succeeds here; `max_depth`: the episode's length in decisions
        instead of the config's; `starts`: start states run in turn instead of k draws from the
        node's pool; `train_from`: the worker's training start states, if not those it is run
        from); returns the iteration's metrics. The successful runs' end states at the node reached
        are kept in `last_ends`."""
        cfg = self.config
        obs = np.asarray(self.node, np.float32)
        if action is None:
            action = self._untried_goal(self.node)
        if action is None:
            action = self.manager.act(obs, mask=self.allowed(self.node))
        macro = self.macro_steps[action]
        pool = starts if starts is not None else self.pools.get(self.node)
        training_pool = train_from if train_from is not None else pool
        in_turn = starts is not None
        worker = self.workers.get(self.worker_key(macro, self.node))
        runs = None
        if (worker is not None and not practice) or macro.kind == RELEASE:
            # a worker learned elsewhere (or earlier) is tried before it is trained here
            runs = self._run(worker, macro, pool, in_turn)
            if macro.kind != RELEASE and np.mean([r[0] for r in runs]) < cfg.skip_training_above:
                runs = None
        if runs is None:
            if self._already_done(macro, pool):
                runs = self._run(worker, macro, pool, in_turn)
            else:
                runs = self._train_and_run(self.worker(macro, self.node), pool, training_pool, in_turn)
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
        self.last_ends = [r[2] for r in successes if r[3] == next_node]
        goal = bool(next_node[-1])
        if macro.kind == GOAL:
            for won, _, end, _, _ in runs:
                tally = self.goal_paths.setdefault(end.history[:-1], [0, 0])
                tally[0] += int(won)
                tally[1] += 1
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
        if macro.kind != RELEASE:
            key = (self.node, action)
            self.fruitless[key] = count_fruitless(self.fruitless.get(key, 0), rate)
        if moved:
            self.reached[(self.node, action)] = (next_node, rate)
        elif (self.node, action) in self.reached:  # keep where it led, note how reliable it is now
            self.reached[(self.node, action)] = (self.reached[(self.node, action)][0], rate)
        q_values = self.manager.q_values(obs)
        q_allowed = q_values[torch.as_tensor(self.allowed(self.node), device=q_values.device)]
        update = self.manager.observe(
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
            "td_loss": math.nan if update is None else update["loss"],
            "q_chosen": float(q_values[action]),
            "q_max": float(q_allowed.max()),
        }
        self.node = next_node
        if goal or self.depth >= (cfg.max_depth if max_depth is None else max_depth):
            self.node, self.depth = self._episode_start(), 0
        return metrics

    def _run(
        self, worker: Worker | None, macro: MacroStep, pool: list[WorldState] | None, in_turn: bool = False
    ) -> list[tuple]:
        """`run_worker` k times from `pool` (drawn, or `in_turn`), counting the env steps."""
        runs = run_worker(self.config, worker, macro, pool, seed=TRAINING.draw(self.rng), in_turn=in_turn)
        self.env_steps += sum(r[1] for r in runs)
        return runs

    def _train_and_run(
        self,
        worker: Worker,
        pool: list[WorldState] | None,
        train_from: list[WorldState] | None,
        in_turn: bool = False,
    ) -> list[tuple]:
        """Train `worker` from `train_from` (`train_worker_while_improving`), run it k times from
        `pool`; while it shows promise but too few of the runs succeed, train and run it again (at
        most `promising_retries` more times). Promise: some of the k runs, or some episodes of the
        last training chunk, succeeded."""
        cfg = self.config
        for _ in range(1 + max(0, cfg.promising_retries)):
            self.train_worker_while_improving(worker, train_from)
            runs = self._run(worker, worker.macro, pool, in_turn)
            rate = float(np.mean([r[0] for r in runs]))
            trained_success = worker.success[-1] if worker.success else math.nan
            promising = rate > 0.0 or (not math.isnan(trained_success) and trained_success > 0.0)
            if rate >= cfg.success_threshold or not promising:
                break
        return runs

    def _untried_goal(self, node: Node) -> int | None:
        """With `try_goal_at_new_nodes`: the target-to-goal macro-step's index if it is allowed at
        `node` and was never tried there (no edge recorded), else None."""
        if not self.config.try_goal_at_new_nodes:
            return None
        allowed = self.allowed(node)
        for index, macro in enumerate(self.macro_steps):
            if macro.kind == GOAL and allowed[index] and (node, index) not in self.edges:
                return index
        return None

    def _episode_start(self) -> Node:
        """The initial node, or (with probability `restart_from_known`) a discovered one."""
        known = [n for n in self.pools if not n[-1]]
        if not known or self.rng.random() >= self.config.restart_from_known:
            return self.root
        weights = np.array([1.0 / math.sqrt(1 + self.novelty.count(n)) for n in known])
        return known[int(self.rng.choice(len(known), p=weights / weights.sum()))]

    def allowed(self, node: Node) -> np.ndarray:
        """Bool ``(n_macro_steps,)``: the macro-steps the manager may pick at `node`: the scene's rules
        (computed on the node's first visit from its start states, or from a fresh layout at the
        root) less, with `mask_fruitless_after`, the fruitless ones (never all of them)."""
        mask = self._scene_mask(node)
        limit = self.config.mask_fruitless_after
        if limit <= 0:
            return mask
        fruitless = np.array([is_fruitless(self.fruitless.get((node, i)), limit) for i in range(len(mask))])
        narrowed = mask & ~fruitless
        return narrowed if narrowed.any() else mask

    def _scene_mask(self, node: Node) -> np.ndarray:
        """The macro-steps the scene's rules allow at `node` (see `allowed`), cached per node."""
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

    def train(self, until: int, callback: Callable[[dict[str, Any]], None] | None = None) -> None:
        """Run manager decisions until `until` iterations in total."""
        while self.iteration < until:
            metrics = self.step()
            if callback is not None:
                callback(metrics)


def _resolve(scene: str) -> SceneSpec:
    from flatland_tools.spec import resolve_scene

    return resolve_scene(scene)
