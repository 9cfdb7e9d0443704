"""Environment steps per second on one core, beside raw physics stepping in the same run.

Prints, for each backend, its numerics (substeps, solver iterations) and the median over `--repeats`
runs of: raw engine stepping (the engine's own motor and step calls, under the same random actions,
with the same substeps), the backend's `step()`, `World.step()` (with the magnet rule), `ToolEnv`
with the state observation, and `ToolEnv` with 84x84 images (schematic, and native where the
engine has a camera); each also as a ratio to raw physics in the same run.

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

try:
    import pybullet as p
except ModuleNotFoundError:  # pragma: no cover - the pymunk half still runs
    p = None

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


def raw_stepper(world: World, actions: np.ndarray) -> Callable[[int], None]:
    """The engine's own motor and step calls for action `i`, as often as the backend makes them per
    control step (no validation, no reads).

    Benchmarks may reach into a backend; nothing in the library does.
    """
    backend = world.backend
    if world.backend_name == "pymunk":
        from pymunk._chipmunk import lib

        space, dt, n = backend._space._space, backend._dt, backend.options.substeps
        motors, rates = backend._motor_ptrs, (-actions * backend._max_speed).tolist()

        def step(i: int) -> None:
            for motor, rate in zip(motors, rates[i], strict=True):
                lib.cpSimpleMotorSetRate(motor, rate)
            for _ in range(n):
                lib.cpSpaceStep(space, dt)

        return step
    client, n = backend._p, backend.options.substeps
    arms = list(zip(world.spec.arms, backend._arm_ids, strict=True))

    def step(i: int) -> None:
        for a, (arm, body) in enumerate(arms):
            client.setJointMotorControlArray(
                body,
                [0, 1, 2],
                p.VELOCITY_CONTROL,
                targetVelocities=[float(v) * arm.max_speed for v in actions[i, 3 * a : 3 * a + 3]],
                forces=[arm.max_torque * backend.options.motor_force_scale] * 3,
            )
        for _ in range(n):
            client.stepSimulation()

    return step


def env_stepper(env: ToolEnv, actions: np.ndarray) -> Callable[[int], None]:
    """`env.step(actions[i])`, resetting when an episode ends (every `max_steps` steps)."""

    def step(i: int) -> None:
        _, _, terminated, truncated, _ = env.step(actions[i])
        if terminated or truncated:
            env.reset()

    return step


def numerics(world: World) -> str:
    """The backend's substeps and solver iterations, as one line."""
    opts = world.backend.options
    dt = world.spec.physics.control_dt / opts.substeps
    return f"{opts.substeps} substeps of {dt * 1000:.2f} ms, {opts.iterations} solver iterations"


def bench_backend(name: str, steps: int, repeats: int) -> None:
    spec = paper_t_tool()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, 6))
    world = World(spec, name)
    settings = numerics(world)
    world.reset(np.random.default_rng(1))
    rows: list[tuple[str, float]] = [("raw engine step", rate(raw_stepper(world, actions), steps, repeats))]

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
        rows.append((label, rate(env_stepper(env, actions.astype(np.float32)), steps, repeats)))
        env.close()

    raw = rows[0][1]
    print(f"\n== {name} (one core, median of {repeats} x {steps} steps; {settings}) ==")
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
