# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.7
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 2. One scene, two physics engines
#
# A `World(spec, backend)` compiles a scene spec into a physics engine behind one contract
# (`flatland_tools.backends.base.Backend`): **pymunk** (2D, top-down, fast: training and tests) or
# **PyBullet** (3D, the paper's engine: verification and 2D-to-3D transfer). The magnet rule,
# salient points, macro-steps and success tests live in `World` and are written once.
#
# In this tutorial you will
#
# 1. build the same scene on both engines and draw them side by side (the schematic renderer)
#    beside PyBullet's own camera,
# 2. run the same scripted oracle plan (build the T, drag the target home) on both,
# 3. snapshot a world mid-motion and restore it, checking that continuing is bit-identical.

# %%
import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import time

import matplotlib.pyplot as plt
import numpy as np

from flatland_tools.report.notebook import show, tutorial_setup

SMALL, OUT = tutorial_setup("02_two_backends")
N_LAYOUTS = 2 if SMALL else 10  # oracle episodes per backend
N_SNAPSHOTS = 3 if SMALL else 20  # snapshot/restore checks per backend


# %% [markdown]
# ## The same scene on both engines
#
# Both worlds are reset to the same random layout (a `numpy` Generator with the same seed draws the
# same tool and target poses). The schematic renderer only reads body poses, so the two pictures
# should be indistinguishable; PyBullet can also render with its own camera
# (`world.backend.render_native(width, height)`, TinyRenderer, no GPU needed).

# %%
from flatland_tools.render import SchematicRenderer
from flatland_tools.spec import paper_t_tool
from flatland_tools.world import World

spec = paper_t_tool()
worlds = {name: World(spec, name) for name in ("pymunk", "pybullet")}
for world in worlds.values():
    world.reset(np.random.default_rng(0))
renderer = SchematicRenderer(spec, 360, 220)

panels = [(f"{name}: schematic", renderer.render(w.body_poses())) for name, w in worlds.items()]
panels.append(("pybullet: native camera", worlds["pybullet"].backend.render_native(360, 220)))
fig, axes = plt.subplots(1, 3, figsize=(15, 3.5))
for ax, (title, image) in zip(axes, panels, strict=True):
    ax.imshow(image)
    ax.set_title(title)
    ax.axis("off")
show(fig, OUT / "two_backends.png")

gap = np.abs(worlds["pymunk"].body_poses() - worlds["pybullet"].body_poses()).max()
print(f"largest pose difference at reset: {gap:.2e} (m or rad)")

# %% [markdown]
# ## The same oracle plan on both
#
# `flatland_tools.oracle` is a scripted inverse-kinematics controller that reads only the `World`
# API, so it drives either engine. `t_tool_subtasks(spec)` is the fixed plan of the paper's four
# sub-tasks (grab crossbar, grab stem, build T, drag target), each a list of macro-steps;
# `run_plan(world, groups)` runs it and counts control steps (0.1 s each) per sub-task.

# %%
from flatland_tools.oracle import run_plan, t_tool_subtasks

groups = t_tool_subtasks(spec)
for name, steps in groups:
    print(f"{name:14s}", " then ".join(s.label for s in steps))

results = {}
for name, world in worlds.items():
    t0 = time.perf_counter()
    rows = []
    for i in range(N_LAYOUTS):
        world.reset(np.random.default_rng(i))
        rows.append(run_plan(world, groups))
    results[name] = rows
    solved = sum(r.success for r in rows)
    print(
        f"{name:8s}: solved {solved}/{N_LAYOUTS} layouts in {time.perf_counter() - t0:.1f} s;"
        f" steps per sub-task of layout 0: {rows[0].steps}"
    )

# %% [markdown]
# The last frame of the plan on each backend (layout `N_LAYOUTS - 1`): the T has been built and
# the target dragged into the goal band at the bottom.

# %%
fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
for ax, (name, world) in zip(axes, worlds.items(), strict=True):
    ax.imshow(renderer.render(world.body_poses()))
    ax.set_title(f"{name}: {'solved' if results[name][-1].success else 'failed'}, {sum(results[name][-1].steps)} steps")
    ax.axis("off")
show(fig, OUT / "oracle_end_states.png")

fig, ax = plt.subplots(figsize=(7, 3.5))
names = [n for n, _ in groups]
for k, (name, rows) in enumerate(results.items()):
    ok = [r.steps for r in rows if r.success]
    if ok:
        mean = np.mean(ok, axis=0)
        ax.bar(np.arange(len(names)) + 0.4 * k - 0.2, mean, width=0.4, label=name)
ax.set_xticks(range(len(names)), names)
ax.set_ylabel("control steps (mean over solved layouts)")
ax.legend()
show(fig, OUT / "oracle_steps.png")

# %% [markdown]
# ## Snapshot and restore
#
# `world.get_state()` returns a plain-data `WorldState` (poses, velocities, joint states, commands,
# welds, released pairs). `world.set_state(state)` rebuilds the engine's world from it. The
# contract: continuing after `get_state()` and continuing after `set_state()` of that state are the
# *same computation*, bit for bit. This is what lets a worker start from the k saved end states of
# the previous macro-step (tutorial 5).
#
# Check it: run random commands for a while, snapshot mid-motion, continue for 20 steps; restore
# the snapshot and replay the same 20 commands; compare every pose exactly.


# %%
def continuation(world, commands):
    out = []
    for c in commands:
        world.step(c)
        out.append(world.body_poses().copy())
    return np.stack(out)


for name, world in worlds.items():
    rng = np.random.default_rng(123)
    identical = 0
    for _ in range(N_SNAPSHOTS):
        world.reset(rng)
        for _ in range(int(rng.integers(5, 30))):
            world.step(rng.uniform(-1, 1, world.n_joints))
        snapshot = world.get_state()
        commands = rng.uniform(-1, 1, (20, world.n_joints))
        first = continuation(world, commands)
        world.set_state(snapshot)
        second = continuation(world, commands)
        identical += int(np.array_equal(first, second))
    print(f"{name:8s}: {identical}/{N_SNAPSHOTS} continuations bit-identical after restore")

for world in worlds.values():
    world.close()

# %% [markdown]
# ## Summary
#
# * `World(spec, "pymunk")` and `World(spec, "pybullet")` are the same scene on two engines; the
#   schematic renderer draws both the same way, PyBullet also has its own camera.
# * The oracle reads only the `World` API, so one plan solves the task on both.
# * `get_state` / `set_state` give bit-identical continuations: start states can be saved and reused.
#
# Next: the gymnasium environments built on the world (tutorial 3).
