"""Scripted-oracle evaluation: does the T plan solve the scene, and is building the T worth it?

Runs the oracle's T plan on `--episodes` seeded random layouts (``np.random.default_rng(seed + i)``)
and prints the success count and the mean/std control steps of each of the paper's four sub-tasks
(Table 2 layout). Then runs the no-construction baselines on the same layouts — one arm raking with
one tool alone (the crossbar, then the stem) — and prints their success next to the T plan's.

    python benchmarks/oracle_eval.py --episodes 100 --seed 0
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from flatland_tools.macro_steps import MacroStep
from flatland_tools.oracle import Oracle, PlanResult, run_plan, single_stick_plan, t_tool_subtasks
from flatland_tools.spec import resolve_scene
from flatland_tools.world import World


def evaluate(
    world: World, groups: list[tuple[str, list[MacroStep]]], episodes: int, seed: int, max_steps: int
) -> list[PlanResult]:
    """Run a grouped plan once per layout ``default_rng(seed + i)``, i < episodes."""
    oracle = Oracle(world)
    results = []
    for i in range(episodes):
        world.reset(np.random.default_rng(seed + i))
        results.append(run_plan(world, groups, max_steps, oracle))
    return results


def step_table(groups: list[tuple[str, list[MacroStep]]], results: list[PlanResult]) -> list[str]:
    """One line per sub-task: how often it succeeded and its mean +- std steps where it did."""
    lines = []
    for k, (name, _) in enumerate(groups):
        done = [r.steps[k] for r in results if len(r.steps) > k and (r.success or k < len(r.steps) - 1)]
        if done:
            lines.append(
                f"  {k + 1}. {name:<22} {len(done):>4}/{len(results)}  {np.mean(done):6.1f} +- {np.std(done):5.1f}"
            )
        else:
            lines.append(f"  {k + 1}. {name:<22} {0:>4}/{len(results)}")
    return lines


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=100, help="number of seeded layouts")
    parser.add_argument("--seed", type=int, default=0, help="layout i uses np.random.default_rng(seed + i)")
    parser.add_argument("--backend", default="pymunk", help="physics backend passed to World")
    parser.add_argument("--scene", default="paper_t_tool", help="preset name or scene file")
    parser.add_argument("--max-steps", type=int, default=300, help="control-step cap per macro-step")
    parser.add_argument("--no-baseline", action="store_true", help="skip the single-stick comparison")
    args = parser.parse_args(argv)

    spec = resolve_scene(args.scene)
    world = World(spec, backend=args.backend)
    print(f"scene {spec.name}, backend {args.backend}, {args.episodes} layouts from seed {args.seed}")

    start = time.perf_counter()
    groups = t_tool_subtasks(spec)
    results = evaluate(world, groups, args.episodes, args.seed, args.max_steps)
    wins = sum(r.success for r in results)
    total = [sum(r.steps) for r in results if r.success]
    print(f"\nT plan: {wins}/{args.episodes} solved ({time.perf_counter() - start:.1f} s)")
    print("  sub-task                  done   steps (mean +- std, where done)")
    print("\n".join(step_table(groups, results)))
    if total:
        print(f"  whole episode                     {np.mean(total):6.1f} +- {np.std(total):5.1f}")
    failures: dict[str, int] = {}
    for r in results:
        if not r.success:
            failures[r.failed or "?"] = failures.get(r.failed or "?", 0) + 1
    if failures:
        print("  failed at: " + ", ".join(f"{k} x{v}" for k, v in sorted(failures.items())))

    if args.no_baseline:
        return
    print("\nSingle stick (no T built) on the same layouts:")
    either = np.zeros(args.episodes, dtype=bool)
    for tool in spec.tools:
        stick = single_stick_plan(spec, tool.name)
        res = evaluate(world, stick, args.episodes, args.seed, args.max_steps)
        ok = np.array([r.success for r in res])
        either |= ok
        arm = stick[0][1][0].a.split(".")[0]
        print(f"  {arm} arm with the {tool.name:<10} {int(ok.sum()):>4}/{args.episodes}")
    print(f"  either stick               {int(either.sum()):>4}/{args.episodes}")
    print(f"  T plan                     {wins:>4}/{args.episodes}")
    world.close()


if __name__ == "__main__":
    main()
