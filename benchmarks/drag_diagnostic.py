"""Is the target-to-goal macro-step learnable from a run's own start states? Two checks on a
state-input run directory (prints its figures; nothing is written):

* ``--oracle``: for every node with saved start states, how often the scripted oracle drags the
  target home from (up to) 10 of them in 300 control steps: which tool configurations work;
* ``--train NODE``: PPO on the drag from NODE's start states, ``--chunks`` x ``--chunk-steps``
  steps, greedy success over 20 runs after each chunk, for the run's own drag worker (continued)
  or, with ``--fresh``, a new one; ``--ppo KEY=VALUE`` overrides the run's PPO settings (to compare
  settings on the same start states), ``--seed`` the PPO seed, ``--log-std-init`` a fresh worker's
  initial log std;
* ``--plan``: for each place in the run's plan that chained polish reached (``plan_pools``), the
  run's own worker greedily from every chained start state gathered there, and for the drag also
  the scripted oracle: whether the plan's weak link is the worker or where the plan leaves the tools.

    .venv/bin/python benchmarks/drag_diagnostic.py runs/quick-state-s2-shared --oracle
    .venv/bin/python benchmarks/drag_diagnostic.py runs/quick-state-s2-shared --train 00000100000000100 --fresh
    .venv/bin/python benchmarks/drag_diagnostic.py runs/quick-state-s3-plan --plan
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import os
import time
from pathlib import Path

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import numpy as np
import torch

from flatland_tools import runs
from flatland_tools.agents.hierarchy.checkpoint import load_trainer
from flatland_tools.agents.hierarchy.trainer import HRLTrainer, make_subtask_env, make_worker_net, run_worker
from flatland_tools.agents.hierarchy.workers import Worker
from flatland_tools.agents.ppo.train import PPOConfig, make_vec_env, train_ppo
from flatland_tools.macro_steps import GOAL
from flatland_tools.oracle import Oracle, run_macro_step
from flatland_tools.spec import resolve_scene
from flatland_tools.world import World


def oracle_per_node(trainer: HRLTrainer, per_node: int = 10) -> None:
    macro = next(m for m in trainer.macro_steps if m.kind == GOAL)
    world = World(resolve_scene(trainer.config.scene), trainer.config.backend)
    oracle = Oracle(world)
    for node, pool in sorted(trainer.pools.items()):
        if node[-1] or not pool:
            continue
        states = pool[:per_node]
        wins = 0
        for state in states:
            world.set_state(state)
            wins += run_macro_step(world, macro, 300, oracle)[0]
        tried = sum(1 for (n, a) in trainer.edges if n == node and trainer.macro_steps[a] == macro)
        print(f"{''.join(map(str, node))}: oracle drags {wins}/{len(states)}; the run tried the drag here: {tried > 0}")
    world.close()


def train_at(
    trainer: HRLTrainer, node_bits: str, chunks: int, fresh: bool, chunk_steps: int, ppo: dict, seed: int
) -> None:
    cfg = trainer.config
    cfg.ppo = PPOConfig(**{**cfg.ppo.to_dict(), **ppo})
    node = tuple(int(c) for c in node_bits)
    if node not in trainer.pools:
        raise SystemExit(f"error: node {node_bits} has no start states in this run")
    pool = trainer.pools[node]
    macro = next(m for m in trainer.macro_steps if m.kind == GOAL)
    if fresh or macro.label not in trainer.workers:
        env = make_subtask_env(cfg, macro, None)
        net = make_worker_net(cfg, env)
        env.close()
        worker = Worker(macro, net, torch.optim.Adam(net.parameters(), lr=cfg.ppo.learning_rate, eps=cfg.ppo.adam_eps))
    else:
        worker = copy.deepcopy(trainer.workers[macro.label])
    cfg.k_start_states = 20
    print(f"node {node_bits}: {len(pool)} start states; {'fresh' if fresh else 'continued'} drag worker; ppo {ppo}")
    start = time.perf_counter()
    for chunk in range(chunks):
        envs = make_vec_env(lambda: make_subtask_env(cfg, macro, pool), cfg.ppo.num_envs)
        stats = train_ppo(
            envs,
            worker.policy(),
            PPOConfig(**{**cfg.ppo.to_dict(), "seed": seed + chunk}),
            chunk_steps,
            optimizer=worker.optimizer,
        )
        envs.close()
        results = run_worker(cfg, worker, macro, pool, seed=1000 + seed + chunk)
        train_success = np.mean(stats["episode_success"]) if stats["episode_success"] else float("nan")
        print(
            f"after {(chunk + 1) * chunk_steps:,} steps: training success {train_success:.2f}, "
            f"greedy success {np.mean([r[0] for r in results]):.2f} over 20 ({time.perf_counter() - start:.0f} s)",
            flush=True,
        )


def plan_links(trainer: HRLTrainer) -> None:
    """Greedy success of each plan step's worker (and, at the drag, the oracle's) from the chained
    start states `polish_chained` gathered at that place in the plan."""
    plan = trainer.planned_sequence()
    if plan is None or not trainer.plan_pools:
        raise SystemExit("error: the run has no plan, or no chained start states (polish it with polish_chained)")
    labels = tuple(m.label for m in plan)
    world = World(resolve_scene(trainer.config.scene), trainer.config.backend)
    for index, macro in enumerate(plan):
        pool = trainer.plan_pools.get(labels[:index])
        if not pool:
            continue
        world.set_state(pool[0])
        worker = trainer.workers.get(trainer.worker_key(macro, world.abstract_state()))
        cfg = dataclasses.replace(trainer.config, k_start_states=len(pool))
        wins = sum(r[0] for r in run_worker(cfg, worker, macro, pool, seed=0, in_turn=True))
        line = f"{index:2d} {macro.label:28s} worker {wins}/{len(pool)}"
        if macro.kind == GOAL:
            oracle = Oracle(world)
            done = 0
            for state in pool:
                world.set_state(state)
                done += run_macro_step(world, macro, trainer.config.worker_max_steps, oracle)[0]
            line += f"; oracle {done}/{len(pool)}"
        print(line, flush=True)
    world.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--oracle", action="store_true")
    parser.add_argument("--plan", action="store_true")
    parser.add_argument("--train", metavar="NODE", default=None, help="node bits, as in metrics.csv")
    parser.add_argument("--chunks", type=int, default=6)
    parser.add_argument("--fresh", action="store_true")
    parser.add_argument("--chunk-steps", type=int, default=65_536)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--log-std-init", type=float, default=None, help="a fresh worker's initial log std")
    parser.add_argument("--ppo", action="append", default=[], metavar="KEY=VALUE", help="e.g. update_epochs=10")
    args = parser.parse_args()
    torch.set_num_threads(1)
    trainer = load_trainer(runs.load_checkpoint(args.run_dir))
    if trainer.config.inputs != "state":
        raise SystemExit("error: pass a run trained with --inputs state")
    if args.oracle:
        oracle_per_node(trainer)
    if args.plan:
        plan_links(trainer)
    if args.log_std_init is not None:
        trainer.config.worker_log_std_init = args.log_std_init
    if args.train:
        train_at(trainer, args.train, args.chunks, args.fresh, args.chunk_steps, parse_overrides(args.ppo), args.seed)


def parse_overrides(pairs: list[str]) -> dict:
    """``["update_epochs=10", "learning_rate=3e-4"]`` -> PPOConfig field values (JSON-typed)."""
    known = set(PPOConfig().to_dict())
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or key not in known:
            raise SystemExit(f"error: --ppo wants KEY=VALUE with KEY one of {sorted(known)}, got {pair!r}")
        out[key] = json.loads(value)
    return out


if __name__ == "__main__":
    main()
