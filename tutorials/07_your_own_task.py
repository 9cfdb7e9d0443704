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
# # 7. Your own task: a new scene file, the same code
#
# Nothing in the environments, the oracle or the learners is specific to the paper's scene: salient
# objects, macro-steps, compatible magnet pairs and abstract states are all derived from the spec.
# So a new task is a new **scene file**. Here we start from the `single_stick` preset (one arm, one
# stick), make the stick longer, move the target, write the scene as TOML, load it by path with
# `scene=path`, and train a worker on it with exactly the code of tutorial 4.

# %%
import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import dataclasses

import gymnasium as gym
import matplotlib.pyplot as plt
import numpy as np
import torch

import flatland_tools.envs  # noqa: F401  (registers the environment ids)
from flatland_tools.agents.hierarchy.trainer import StateKeyPolicy as StateInput  # Dict({"state": ...}) -> MLP input
from flatland_tools.agents.networks import MLPActorCritic
from flatland_tools.agents.ppo.train import PPOConfig, evaluate_policy, make_vec_env, train_ppo
from flatland_tools.envs import SubtaskEnv
from flatland_tools.render import SchematicRenderer
from flatland_tools.report.notebook import show, tutorial_setup
from flatland_tools.spec import load, save, single_stick
from flatland_tools.world import World

SMALL, OUT = tutorial_setup("07_your_own_task")
STEPS = 12_288 if SMALL else 40_960
EVAL_EPISODES = 5 if SMALL else 20
torch.set_num_threads(1)
torch.manual_seed(0)


# %% [markdown]
# ## Write a scene file
#
# The variant: the stick is 0.55 m instead of 0.40 m and gets a third magnet in its middle, and the
# target sits on the left, at (0.55, 0.90) m. You could equally write this TOML by hand (or edit
# `scenes/single_stick.toml`); `save` is just the quickest way to get a valid file to start from.

# %%
base = single_stick()
stick = dataclasses.replace(base.tool("stick"), length=0.55, magnets=(-0.5, 0.0, 0.5))
target = dataclasses.replace(base.target, position=(0.55, 0.90))
mine = dataclasses.replace(base, name="long_stick_left_target", tools=(stick,), target=target)
scene_path = save(mine, OUT / "long_stick_left_target.toml")
text = scene_path.read_text()
print(text[text.index("[[tools]]") : text.index("[target]") + 120])
assert load(scene_path) == mine

# %% [markdown]
# ## Load it by path
#
# Every environment id takes `scene=` a preset name or a `.json`/`.toml` path. The macro-steps
# follow from the new scene: 1 hand + 3 stick magnets + the target = C(5, 2) = 10 pairs, plus
# target-to-goal and one release: 12.

# %%
env = gym.make("flatland_tools/ToolEnv-v0", scene=str(scene_path), inputs="vision+proprio", render_mode="rgb_array")
env.reset(seed=0)
world = env.unwrapped.world
print("scene:", env.unwrapped.spec_scene.name)
print(len(world.macro_steps), "macro-steps:", [m.label for m in world.macro_steps])
print("compatible pairs:", world.compatible_pairs)
frames = {"preset single_stick": None, "your scene": env.render()}
env.close()
preset_world = World(base, "pymunk")
frames["preset single_stick"] = SchematicRenderer(base).render(preset_world.body_poses())
preset_world.close()

fig, axes = plt.subplots(1, 2, figsize=(11, 3.5))
for ax, (title, image) in zip(axes, frames.items(), strict=True):
    ax.imshow(image)
    ax.set_title(title)
    ax.axis("off")
show(fig, OUT / "your_scene.png")

# %% [markdown]
# ## Train a worker on it, with the same code
#
# The macro-step: bring the hand to the stick's new middle magnet (`"arm.hand -> stick.1"`). Same
# `SubtaskEnv`, `train_ppo`, `MLPActorCritic` and settings as the state worker of tutorial 4 (swap in
# `FrameStackImage` + `WorkerNet` for pixels).

# %%
MACRO = "arm.hand -> stick.1"


def make_env():
    return SubtaskEnv(scene=str(scene_path), macro_step=MACRO, inputs="state", max_steps=100)


probe = make_env()
net = StateInput(MLPActorCritic(probe.observation_space["state"].shape[0], probe.action_space.shape[0], hidden=128))
before = evaluate_policy(probe, net, episodes=EVAL_EPISODES, seed=1000)
envs = make_vec_env(make_env, 8)
config = PPOConfig(num_envs=8, num_steps=64, minibatch_size=256, anneal_lr=False, learning_rate=1e-3, seed=0)
stats = train_ppo(envs, net, config, STEPS)
envs.close()
after = evaluate_policy(probe, net, episodes=EVAL_EPISODES, seed=1000)
print(
    f"greedy success before training {np.mean(before['success']):.0%}, after {stats['global_step']} steps "
    f"({stats['time_s']:.0f} s): {np.mean(after['success']):.0%}"
)

updates = [u for u in stats["updates"] if not np.isnan(u["success_rate"])]
fig, ax = plt.subplots(figsize=(7, 3.5))
ax.plot([u["global_step"] for u in updates], [u["success_rate"] for u in updates], marker=".")
ax.set_xlabel("environment steps")
ax.set_ylabel("training success rate per rollout")
ax.set_ylim(-0.05, 1.05)
ax.set_title(f"{mine.name}: {MACRO}")
show(fig, OUT / "worker_on_your_scene.png")

# %% [markdown]
# ## One greedy attempt, as a film strip

# %%
from flatland_tools.report.media import film_strip

obs, _ = probe.reset(seed=2024)
renderer = SchematicRenderer(mine, 240, 133)
shots = [renderer.render(probe.world.body_poses())]
done = False
while not done:
    with torch.no_grad():
        batch = {"state": torch.as_tensor(obs["state"])[None]}
        action, *_ = net.get_action_and_value(batch, deterministic=True)
    obs, _, terminated, truncated, info = probe.step(np.clip(action[0].numpy(), -1, 1))
    shots.append(renderer.render(probe.world.body_poses()))
    done = terminated or truncated
probe.close()
fig, ax = plt.subplots(figsize=(10, 3))
ax.imshow(film_strip(shots, count=4, columns=4))
ax.set_title(f"success={info['is_success']} after {info['steps']} steps")
ax.axis("off")
show(fig, OUT / "greedy_attempt.png")

# %% [markdown]
# ## Going further
#
# * Train the whole hierarchy on your scene: `flatland-train --scene path/to/scene.toml --profile quick`
#   (the CLI's `--scene` takes the same file), then `flatland-eval`.
# * The scripted oracle plans any pair macro-step of any scene (`flatland_tools.oracle.run_macro_step`);
#   its fixed T plan (`t_tool_plan`) needs a two-magnet tool, a tool with a middle magnet and two arms.
# * Magnet rules (`MagnetRules`: which kinds weld, the release separation) are part of the spec too.
