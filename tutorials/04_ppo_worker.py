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
# # 4. A PPO worker learns one macro-step
#
# In the hierarchy, every macro-step has its own **worker**: a PPO policy that turns observations
# into joint commands until the macro-step succeeds. Here we train the worker for
# `"right.hand -> crossbar.1"` (bring the right hand to the crossbar's middle magnet) on its own.
#
# * The environment is `SubtaskEnv`: reward = 10 x the progress in the pair's distance (metres) per
#   step + 10 on success; an episode ends on success or after `max_steps` control steps.
# * For pixels, `FrameStackImage` stacks the last 4 frames (motion is visible) and `WorkerNet` is
#   the paper's Fig. 3 network (Nature CNN on the frames, proprioception concatenated, FC 512, a
#   Gaussian actor and a critic sharing the trunk).
# * `train_ppo(envs, net, PPOConfig(...), total_steps)` is a plain CleanRL-style loop; it returns
#   per-episode successes, so we can watch the success rate climb.
#
# We compare vision + proprioception with vision only, and, because pixel PPO needs tens of
# thousands of steps, also train the fast `inputs="state"` worker (a small MLP on the true state),
# which learns this reach in about 10k steps, a few seconds of CPU.

# %%
import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import time

import matplotlib.pyplot as plt
import numpy as np
import torch

from flatland_tools.agents.networks import MLPActorCritic, WorkerNet
from flatland_tools.agents.ppo.train import PPOConfig, evaluate_policy, make_vec_env, train_ppo
from flatland_tools.envs import FrameStackImage, SubtaskEnv
from flatland_tools.report.notebook import show, tutorial_setup

SMALL, OUT = tutorial_setup("04_ppo_worker")
PIXEL_STEPS = 1_024 if SMALL else 16_384  # per pixel worker (the paper's profile uses 32,768 per decision)
STATE_STEPS = 12_288 if SMALL else 24_576
EVAL_EPISODES = 5 if SMALL else 20
MACRO = "right.hand -> crossbar.1"
MAX_STEPS = 100  # 10 s of control per attempt
torch.set_num_threads(1)  # fastest on a small shared CPU
torch.manual_seed(0)


# %% [markdown]
# ## The worker's environment
#
# Each reset starts from a fresh random layout here (in the hierarchy it starts from the k saved
# end states of the previous macro-step). Let us look at what the pixel worker sees: 4 stacked
# 84 x 84 frames plus 12 proprioceptive numbers.


# %%
def pixel_env(inputs="vision+proprio"):
    return FrameStackImage(SubtaskEnv(macro_step=MACRO, inputs=inputs, max_steps=MAX_STEPS), k=4)


probe = pixel_env()
obs, info = probe.reset(seed=0)
print({k: (v.shape, v.dtype) for k, v in obs.items()}, "| distance to go:", round(info["distance"], 3), "m")
for _ in range(6):
    obs, *_ = probe.step(probe.action_space.sample())
fig, axes = plt.subplots(1, 4, figsize=(12, 3))
for i, ax in enumerate(axes):
    ax.imshow(obs["image"][i])
    ax.set_title(f"frame t-{3 - i}")
    ax.axis("off")
show(fig, OUT / "stacked_frames.png")
probe.close()

# %% [markdown]
# ## Train from pixels + proprioception, and from pixels only
#
# Same network class and PPO settings for both; `WorkerNet.from_spaces` leaves out the
# proprioception input when the observation has no `proprio` key.

# %%
PIXEL_PPO = PPOConfig(num_envs=8, num_steps=64, minibatch_size=256, update_epochs=4, anneal_lr=False, seed=0)


def train(make_env, make_net, config, steps):
    envs = make_vec_env(make_env, config.num_envs)
    net = make_net(envs)
    t0 = time.perf_counter()
    stats = train_ppo(envs, net, config, steps)
    envs.close()
    stats["wall_s"] = time.perf_counter() - t0
    return net, stats


runs = {}
for inputs in ("vision+proprio", "vision"):
    net, stats = train(
        lambda inputs=inputs: pixel_env(inputs),
        lambda envs: WorkerNet.from_spaces(envs.single_observation_space, envs.single_action_space),
        PIXEL_PPO,
        PIXEL_STEPS,
    )
    runs[inputs] = (net, stats, lambda inputs=inputs: pixel_env(inputs))
    print(
        f"{inputs:15s}: {stats['global_step']} steps in {stats['wall_s']:.0f} s "
        f"({stats['steps_per_second']:.0f} steps/s), {len(stats['episode_success'])} episodes"
    )

# %% [markdown]
# ## The fast state worker
#
# With `inputs="state"` the observation is a flat vector: proprioception, every salient position and
# the connection status. An `MLPActorCritic` learns the reach in ~10k steps. `train_ppo` feeds
# networks the observation dict, so the adapter the hierarchy itself uses (`StateKeyPolicy` in
# `flatland_tools.agents.hierarchy.trainer`) hands the MLP the `"state"` entry.

# %%
from flatland_tools.agents.hierarchy.trainer import StateKeyPolicy as StateInput  # Dict({"state": ...}) -> MLP input


def state_env():
    return SubtaskEnv(macro_step=MACRO, inputs="state", max_steps=MAX_STEPS)


STATE_PPO = PPOConfig(num_envs=8, num_steps=64, minibatch_size=256, anneal_lr=False, learning_rate=1e-3, seed=0)
n_state = state_env().observation_space["state"].shape[0]
net, stats = train(state_env, lambda envs: StateInput(MLPActorCritic(n_state, 6, hidden=128)), STATE_PPO, STATE_STEPS)
runs["state"] = (net, stats, state_env)
print(
    f"state          : {stats['global_step']} steps in {stats['wall_s']:.0f} s "
    f"({stats['steps_per_second']:.0f} steps/s), {len(stats['episode_success'])} episodes"
)

# %% [markdown]
# ## Watch success climb
#
# Each point is the success rate of the training episodes (sampled actions) that ended within a
# window of 1,024 environment steps. A failed attempt lasts `MAX_STEPS` steps, so in the very first
# window only quick successes have ended yet, so that first point can read high.


# %%
def binned(end_steps, success, width=1024):
    end_steps, success = np.asarray(end_steps), np.asarray(success, float)
    bins = end_steps // width
    keys = np.unique(bins)
    return (keys + 0.5) * width, np.array([success[bins == k].mean() for k in keys])


fig, ax = plt.subplots(figsize=(8, 4))
for name, (_, stats, _) in runs.items():
    if stats["episode_success"]:
        x, y = binned(stats["episode_end_steps"], stats["episode_success"])
        ax.plot(x, y, marker="o", label=f"{name} ({stats['global_step']} steps)")
ax.set_xlabel("environment steps")
ax.set_ylabel("training success rate")
ax.set_ylim(-0.05, 1.05)
ax.set_title(f"worker for '{MACRO}'")
ax.legend()
show(fig, OUT / "success_curves.png")

# %% [markdown]
# ## Greedy evaluation
#
# `evaluate_policy` runs the policy's mean action on fresh seeded layouts.

# %%
for name, (net, stats, make_env) in runs.items():
    env = make_env()
    result = evaluate_policy(env, net, episodes=EVAL_EPISODES, seed=1000)
    env.close()
    print(
        f"{name:15s} after {stats['global_step']:6d} steps: greedy success "
        f"{np.mean(result['success']):.0%} over {EVAL_EPISODES} episodes, mean length {np.mean(result['lengths']):.0f}"
    )

# %% [markdown]
# ## Summary
#
# * A worker is `train_ppo` on a `SubtaskEnv` (+ `FrameStackImage` and `WorkerNet` for pixels).
# * From pixels, success climbs slowly (the paper trains each worker for many thousands of steps);
#   proprioception helps, since the arm's joint angles need not be read off the picture.
# * The state worker shows the same loop learning in seconds: handy for experiments.
# * On pixels, most of the time goes into the update (4 epochs of a 1.7M-parameter network), while
#   the envs and the acting pass wait. `OverlappedPPO(make_env, net, config).learn(steps)`
#   (`flatland_tools.agents.ppo.overlapped`) steps and acts in a second process while this one
#   updates: two cores, at the cost of acting with the weights from one update earlier (the loss
#   takes its ratio against the policy that really acted). `make_env` must then be picklable: a
#   module-level function or `functools.partial`, not a lambda.
#
# Next: the manager that chooses which macro-step to learn next (tutorial 5).
