"""Environment steps per second on one core, beside raw physics stepping in the same run.

Prints, for each backend, the median over `--repeats` runs of: raw engine stepping with the same
substeps, the backend's `step()`, `World.step()` (with the magnet rule), `ToolEnv` with the state
observation, and `ToolEnv` with 84x84 images (schematic, and native where the engine has a camera);
each also as a ratio to raw physics.

    python benchmarks/env_throughput.py [--backend pymunk pybullet] [--steps 2000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable

import numpy as np

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

from flatland_tools.envs import ToolEnv
from flatland_tools.spec import paper_t_tool
from flatland_tools.world import World


def rate(step: Callable[[int], None], steps: int, repeats: int) -> float:
    """Median steps per second of `step(i)` over `repeats` runs of `steps` calls."""
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        for i in range(steps):
            step(i)
        rates.append(steps / (time.perf_counter() - start))
    return statistics.median(rates)


def raw_stepper(world: World) -> Callable[[int], None]:
    """The engine's own step, called as often as the backend calls it per control step.

    Benchmarks may reach into a backend; nothing in the library does.
    """
    backend = world.backend
    if world.backend_name == "pymunk":
        space, dt, n = backend._space, backend._dt, backend.options.substeps

        def step(_: int) -> None:
            for _ in range(n):
                space.step(dt)

        return step
    client, n = backend._p, backend.options.substeps

    def step(_: int) -> None:
        for _ in range(n):
            client.stepSimulation()

    return step


def bench_backend(name: str, steps: int, repeats: int) -> None:
    spec = paper_t_tool()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, 6))
    world = World(spec, name)
    world.reset(np.random.default_rng(1))
    rows: list[tuple[str, float]] = [("raw engine step", rate(raw_stepper(world), steps, repeats))]

    def backend_step(i: int) -> None:
        world.backend.apply_action(actions[i])
        world.backend.step()

    world.reset(np.random.default_rng(1))
    rows.append(("backend.step", rate(backend_step, steps, repeats)))
    world.reset(np.random.default_rng(1))
    rows.append(("World.step (magnet rule)", rate(lambda i: world.step(actions[i]), steps, repeats)))
    world.close()

    cameras = ["schematic"] + (["native"] if name == "pybullet" else [])
    configs = [("ToolEnv state obs", {"inputs": "state"})] + [
        (f"ToolEnv 84x84 {camera} image+proprio", {"inputs": "vision+proprio", "camera": camera}) for camera in cameras
    ]
    for label, kwargs in configs:
        env = ToolEnv(backend=name, **kwargs)
        env.reset(seed=0)
        acts = actions.astype(np.float32)
        rows.append((label, rate(lambda i, env=env, acts=acts: env.step(acts[i]), steps, repeats)))
        env.close()

    raw = rows[0][1]
    print(f"\n== {name} (one core, median of {repeats} x {steps} steps) ==")
    print(f"{'what':42s} {'steps/s':>10s} {'vs raw':>8s}")
    for label, value in rows:
        print(f"{label:42s} {value:10.0f} {value / raw:8.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--backend", nargs="+", default=["pymunk", "pybullet"], choices=["pymunk", "pybullet"])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    for name in args.backend:
        try:
            bench_backend(name, args.steps, args.repeats)
        except ModuleNotFoundError as exc:
            print(f"\n== {name}: skipped ({exc}) ==")


if __name__ == "__main__":
    main()
