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
# # 5. The manager: Double DQN over macro-steps, driven by novelty
#
# The **manager** chooses the next macro-step. It sees only the **abstract state**: which of the
# 16 compatible magnet pairs are welded, plus whether the target is home (17 bits). Its actions are
# the 31 macro-steps. It learns with Double DQN (`flatland_tools.agents.manager.ddqn`), with an SMDP
# discount `gamma ** steps` over the primitive steps a macro-step took.
#
# The goal reward is far away (five macro-steps in the right order), so the manager is rewarded
# for **novelty**: reaching an abstract state it has never seen (`NoveltyBonus`, the paper's
# curiosity). A new state is reached only when a worker learns its macro-step well enough: the
# worker is run k = 5 times from the node's saved **start states**; if enough runs succeed, their
# end states become the start states of the new node (`trainer.pools`). That is how the hierarchy
# climbs: grab a stick, then grab the other, then join them...
#
# We use `inputs="state"` workers here so that every worker trains in seconds.

# %%
import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


import matplotlib.pyplot as plt
import numpy as np
import torch

from flatland_tools.agents.hierarchy.trainer import HRLTrainer, profile_config, run_worker
from flatland_tools.agents.manager.curiosity import NoveltyBonus
from flatland_tools.macro_steps import resolve_macro_step
from flatland_tools.render import SchematicRenderer
from flatland_tools.report.notebook import show, tutorial_setup
from flatland_tools.spec import resolve_scene
from flatland_tools.world import World

SMALL, OUT = tutorial_setup("05_manager_curiosity")
ITERATIONS = 20 if SMALL else 120  # manager decisions in the loop below
torch.set_num_threads(1)  # many threads on a small shared CPU slow PPO down a lot


# %% [markdown]
# ## Novelty, on its own
#
# `NoveltyBonus` counts visits to hashable abstract states. In `first_visit` mode (the paper's) a
# state pays `scale` once; `inverse_sqrt` pays `scale / sqrt(n)` on the n-th visit.

# %%
for mode in NoveltyBonus.MODES:
    bonus = NoveltyBonus(scale=1.0, mode=mode)
    paid = [bonus(s) for s in [(0, 0), (1, 0), (0, 0), (1, 0), (1, 0), (1, 1)]]
    print(f"{mode:12s} bonuses: {np.round(paid, 2).tolist()} | distinct states: {len(bonus)}")

# %% [markdown]
# ## A trainer, and one decision by hand
#
# `HRLTrainer(config)` holds the manager, one worker per macro-step, the novelty counts, the start
# state pools and the edges discovered. `profile_config("smoke", ...)` gives small numbers; we keep
# k = 5 start states as in the paper.
#
# First we do by hand what one manager decision does, for the macro-step
# `"right.hand -> crossbar.0"`: train its worker, run it k times, and look at where it ends.

# %%
config = profile_config(
    "smoke",
    inputs="state",
    seed=0,
    iterations=ITERATIONS,
    k_start_states=5,
    worker_steps=4096,
    worker_max_steps=100,
    ppo={"num_envs": 8, "num_steps": 64, "minibatch_size": 256, "update_epochs": 4, "learning_rate": 1e-3},
    ddqn={"eps_decay_steps": ITERATIONS},
)
trainer = HRLTrainer(config)
spec = resolve_scene(config.scene)
probe = World(spec, config.backend)
pairs = probe.compatible_pairs
probe.close()


def describe(node):
    """An abstract state in words: the welded pairs and target-in-goal."""
    welded = [f"{a}+{b}" for (a, b), bit in zip(pairs, node[:-1], strict=True) if bit]
    return ("{" + ", ".join(welded) + "}" if welded else "{nothing welded}") + (" + target home" if node[-1] else "")


print("root abstract state:", trainer.root, "=", describe(trainer.root))
macro = resolve_macro_step(trainer.macro_steps, "right.hand -> crossbar.0")
worker = trainer.worker(macro)
for _ in range(3):  # train in chunks of config.worker_steps until it is good enough
    stats = trainer.train_worker(worker, None)
    print(f"trained {worker.steps} steps, training success {worker.success[-1]:.0%}")
    if worker.success[-1] > 0.8:
        break
# each run: (success, steps, end state, end abstract state, ...)
results = [run[:4] for run in run_worker(config, worker, macro, None, seed=0)]
for ok, steps, _, node in results:
    print(f"  run: success={ok} steps={steps:3d} end node={describe(node)} novelty bonus={trainer.novelty.peek(node)}")

# %% [markdown]
# The successful end states (world snapshots) are what the next macro-step would start from: the
# "k = 5 start states" of the new node. Here they are.

# %%
renderer = SchematicRenderer(spec, 240, 147)
good = [state for ok, _, state, _ in results if ok]
world = World(spec, config.backend)
if good:
    fig, axes = plt.subplots(1, len(good), figsize=(3.2 * len(good), 2.4), squeeze=False)
    for ax, state in zip(axes[0], good, strict=True):
        world.set_state(state)
        ax.imshow(renderer.render(world.body_poses()))
        ax.axis("off")
    fig.suptitle(f"start states of {describe(results[0][3])}")
    show(fig, OUT / "start_states_by_hand.png")

# %% [markdown]
# ## The loop: the manager explores
#
# `trainer.step()` makes one decision: epsilon-greedy DDQN picks a macro-step at the current node,
# its worker trains from the node's start states, runs k times, and if at least
# `success_threshold` of the runs succeed the manager moves to the node reached and is paid its
# novelty (minus a small decision cost). Most of the 31 macro-steps are impossible from a given node
# (a hand cannot reach the far stick, the target is out of reach): those pay nothing, so novelty
# steers the manager toward the few that open new states.

# %%
history = []
trainer.train(ITERATIONS, callback=history.append)
for m in history:
    print(
        f"{m['iteration']:3d} eps={m['epsilon']:.2f} {m['macro_step']:26s} success={m['worker_success']:.0%}"
        f" reward={m['reward']:+.2f} novel states={m['novel_states']}"
    )

fig, axes = plt.subplots(1, 2, figsize=(11, 3.5))
its = [m["iteration"] for m in history]
axes[0].step(its, [m["novel_states"] for m in history], where="post")
axes[0].set_xlabel("manager decision")
axes[0].set_ylabel("distinct abstract states seen")
axes[1].plot(its, [m["epsilon"] for m in history])
axes[1].set_xlabel("manager decision")
axes[1].set_ylabel("epsilon (exploration)")
show(fig, OUT / "discovery.png")

# %% [markdown]
# ## What the trainer discovered
#
# `trainer.pools` maps each discovered node to its saved start states; `trainer.edges` records, per
# (node, macro-step), the node reached, the worker's success rate and its mean steps.
# `trainer.greedy_sequence()` is the manager's current plan from the root.

# %%
print("novelty counts:")
for node, count in trainer.novelty.counts.items():
    print(f"  visits={count:3d} {describe(node)}")
print("start-state pools:")
for node, states in trainer.pools.items():
    print(f"  {len(states)} start states for {describe(node)}")
print("edges that moved the manager:")
for (node, action), (nxt, rate, steps) in trainer.edges.items():
    if nxt != node:
        print(
            f"  {describe(node)} --{trainer.macro_steps[action].label}"
            f" ({rate:.0%}, {steps:.0f} steps)--> {describe(nxt)}"
        )
print("greedy plan:", " | ".join(m.label for m in trainer.greedy_sequence()))
world.close()

# %% [markdown]
# ## Summary
#
# * The manager acts on abstract states (weld bits + target-in-goal) with Double DQN.
# * Novelty pays for reaching unseen abstract states, which only happens when a worker has learned
#   its macro-step; the workers' successful end states seed the next node's start states.
# * With more decisions (the `quick` and `paper` profiles) the chain grows toward the T.
#
# Next: the whole pipeline from the command line, and the paper's tables (tutorial 6).
