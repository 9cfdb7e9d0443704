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
# # 3. The environments: primitive control, observations, macro-steps
#
# Three gymnasium environments are registered when you import `flatland_tools.envs`:
#
# | id | actions | for |
# |---|---|---|
# | `flatland_tools/ToolEnv-v0` | 6 joint speeds in [-1, 1] | the whole task, sparse goal reward |
# | `flatland_tools/SubtaskEnv-v0` | 6 joint speeds | one macro-step (a worker, tutorial 4) |
# | `flatland_tools/ManagerEnv-v0` | Discrete(31) macro-steps | the manager (tutorial 5) |
#
# In this tutorial you will look at a `ToolEnv` observation (image + proprioception), list the 31
# macro-steps the scene's salient objects define, see how little a random agent achieves, and let
# the scripted oracle solve the task through `ManagerEnv`.

# %%
import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


import gymnasium as gym
import matplotlib.pyplot as plt
import numpy as np

import flatland_tools.envs  # noqa: F401  (registers the environment ids)
from flatland_tools.report.notebook import show, tutorial_setup

SMALL, OUT = tutorial_setup("03_environments")
RANDOM_EPISODES = 2 if SMALL else 10
RANDOM_STEPS = 300 if SMALL else 4000  # ToolEnv's own limit is 4000 control steps (400 s)
ORACLE_EPISODES = 2 if SMALL else 10


# %% [markdown]
# ## ToolEnv: primitive control
#
# An action is 6 joint-speed commands in [-1, 1] (left arm's shoulder, elbow, wrist, then the right
# arm's), held for one control step of 0.1 s. The reward is 1 only when the target's centre enters
# the goal band at the bottom. Actions of the wrong shape or with NaN raise an error; finite values
# outside [-1, 1] are clipped.
#
# The observation (`inputs="vision+proprio"`, the paper's best setting) is a dict:
#
# * `image`: an 84 x 84 RGB schematic top-down frame (the 1.8 : 1.1 arena squashed, as in the paper),
# * `proprio`: the 6 joint angles (rad) then the 6 joint velocities (rad/s).
#
# `inputs="vision"` drops proprioception; `inputs="state"` gives a flat vector (proprio, salient
# positions, connection status) for fast non-pixel experiments.

# %%
env = gym.make(
    "flatland_tools/ToolEnv-v0",
    backend="pymunk",
    scene="paper_t_tool",
    inputs="vision+proprio",
    render_mode="rgb_array",
)
obs, info = env.reset(seed=0)
print("action space:", env.action_space)
print("image:", obs["image"].shape, obs["image"].dtype, "| proprio:", obs["proprio"].shape, obs["proprio"].dtype)
print("joint angles (deg):", np.degrees(obs["proprio"][:6]).round(1))
print("info:", {k: v for k, v in info.items() if k != "abstract_state"})

fig, axes = plt.subplots(1, 2, figsize=(10, 3.5), gridspec_kw={"width_ratios": [1, 1.6]})
axes[0].imshow(obs["image"])
axes[0].set_title("observation image (84 x 84)")
axes[1].imshow(env.render())
axes[1].set_title("env.render() (360 x 220)")
for ax in axes:
    ax.axis("off")
show(fig, OUT / "observation.png")

# %% [markdown]
# ## Macro-steps from salient objects
#
# The world's **salient objects** are every magnet (hands first) plus the target. A macro-step is
# "bring these two salient objects together": with 2 hands, 5 tool magnets and the target that is
# C(8, 2) = 28 pairs, plus "target -> goal" and one release per arm: **31** macro-steps. They are
# derived from the scene, not hand-written, so a new scene gets its own (tutorial 7).
#
# A pair of *compatible* magnets succeeds when they weld; other pairs succeed when they touch.

# %%
world = env.unwrapped.world
print("salient objects:", world.salient)
print(len(world.macro_steps), "macro-steps:")
for i, step in enumerate(world.macro_steps):
    print(f"  {i:2d} {step.label}")
print(len(world.compatible_pairs), "compatible magnet pairs (they define the abstract state):", world.compatible_pairs)

# %% [markdown]
# ## A random agent
#
# Uniform random joint commands almost never build a T, let alone drag the target home. We count
# how often the random agent welds anything, and record the best it gets the target.

# %%
rng = np.random.default_rng(0)
random_rows = []
for ep in range(RANDOM_EPISODES):
    obs, info = env.reset(seed=ep)
    welds, lowest = set(), float(world.target_pose()[1])
    for _ in range(RANDOM_STEPS):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
        welds.update(world.connections())
        lowest = min(lowest, float(world.target_pose()[1]))
        if terminated or truncated:
            break
    random_rows.append((info["is_success"], len(welds), lowest))
    print(f"episode {ep}: success={info['is_success']} distinct welds seen={len(welds)} lowest target y={lowest:.2f} m")
last_random_frame = env.render()
env.close()

# %% [markdown]
# ## The oracle agent via ManagerEnv
#
# `ManagerEnv` is the semi-MDP the manager acts in: an action is the *index* of a macro-step; a
# worker policy (by default the scripted oracle) then issues primitive commands until the
# macro-step succeeds or its step cap (300) is hit. The observation is the connection status of the
# 16 compatible pairs plus target-in-goal; `info["primitive_steps"]` says how many control steps the
# macro-step took (for an SMDP discount).
#
# The oracle's T plan, as macro-step indices, solves the task (we use `inputs="state"` here: the
# manager's observation does not need pixels, and the oracle reads the world directly).

# %%
from flatland_tools.oracle import t_tool_plan

menv = gym.make("flatland_tools/ManagerEnv-v0", inputs="state", render_mode="rgb_array")
plan = t_tool_plan(menv.unwrapped.spec_scene)
index = {m: i for i, m in enumerate(menv.unwrapped.macro_steps)}
print("plan:", [f"{index[m]}:{m.label}" for m in plan])
oracle_rows = []
for ep in range(ORACLE_EPISODES):
    obs, info = menv.reset(seed=ep)
    total = 0
    for macro in plan:
        obs, reward, terminated, truncated, info = menv.step(index[macro])
        total += info["primitive_steps"]
        if ep == 0:
            print(
                f"  {macro.label:26s} success={info['macro_success']} steps={info['primitive_steps']:3d}"
                f" connected pairs={int(obs[:-1].sum())} target in goal={bool(obs[-1])}"
            )
    oracle_rows.append((info["is_success"], total))
print(
    f"oracle solved {sum(s for s, _ in oracle_rows)}/{ORACLE_EPISODES} episodes, "
    f"mean {np.mean([t for _, t in oracle_rows]):.0f} control steps"
)
oracle_frame = menv.render()
menv.close()

fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
axes[0].imshow(last_random_frame)
axes[0].set_title(f"random agent after {RANDOM_STEPS} steps")
axes[1].imshow(oracle_frame)
axes[1].set_title("oracle via ManagerEnv: done")
for ax in axes:
    ax.axis("off")
show(fig, OUT / "random_vs_oracle.png")

# %% [markdown]
# ## Summary
#
# * `ToolEnv` is the raw task: 6 joint speeds, image + proprio observations, a sparse reward.
# * The 31 macro-steps come from the scene's salient objects.
# * Random control goes nowhere; composing macro-steps (here with the oracle as worker) solves it.
#
# Next: learn one macro-step with PPO (tutorial 4).
