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
# # 8. From state to pixels: a privileged teacher and DAgger
#
# A worker that sees salient positions (`inputs="state"`, a small MLP) trains ~15x faster on this
# CPU than one that sees 4 stacked 84x84 frames through the paper's CNN. The hierarchy can therefore
# be learned with state workers, and each learned worker then *teaches* a pixel worker:
#
# 1. the pixel student acts in `SubtaskEnv` (images, or images + proprioception);
# 2. the state teacher labels every state the student visits with its own greedy action;
# 3. the student is trained by regression on all labels so far (DAgger: the student learns to
#    recover from its own mistakes, which plain behaviour cloning never shows it).
#
# The manager (its Q-network, the discovered abstract states and their start states) is carried
# over unchanged. `flatland-train --inputs vision+proprio` does all of this by itself: its
# `distill` stage runs DAgger stages from the state teacher, each going on from the last kept
# students; from the second stage on the students also run their own sequence on fresh training
# layouts and the states they reach join the teacher's start states (a student's next macro-step
# begins where the *student* left the world), and a stage is kept only if the students validate
# better (`pipeline.distill_*` config fields).

# %%
import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import json
import shutil

import matplotlib.pyplot as plt

from flatland_tools import runs
from flatland_tools.agents.hierarchy.checkpoint import load_trainer
from flatland_tools.agents.hierarchy.distill import DistillConfig, distill_worker
from flatland_tools.agents.hierarchy.trainer import HRLTrainer, profile_config, run_worker
from flatland_tools.cli import train_main
from flatland_tools.report.notebook import show, tutorial_setup

SMALL, OUT = tutorial_setup("08_state_to_pixels")
TEACHER_RUN = OUT / "teacher"
shutil.rmtree(TEACHER_RUN, ignore_errors=True)

# %% [markdown]
# ## A state-input teacher
#
# A tiny hierarchical run with state workers. Its workers for reaching macro-steps learn within a
# few thousand steps (see tutorial 4).

# %%
(OUT / "teacher.json").write_text(json.dumps({"iterations": 4 if SMALL else 40}))
train_main(
    ["--profile", "smoke", "--inputs", "state", "--config", str(OUT / "teacher.json"), "--out", str(TEACHER_RUN)]
)
teacher = load_trainer(runs.load_checkpoint(TEACHER_RUN))
best = max(teacher.workers.values(), key=lambda w: w.success[-1] if w.success else 0.0)
print("teacher's best worker:", best.macro.label, "training success", best.success[-1:])

# %% [markdown]
# ## One worker, distilled
#
# `distill_worker` runs the DAgger rounds for one macro-step. The first round executes the teacher's
# action half of the time (`beta`), so the student sees where the teacher goes.

# %%
config = profile_config("smoke", inputs="vision+proprio", worker_max_steps=teacher.config.worker_max_steps)
student_trainer = HRLTrainer(config)
student = student_trainer.worker(best.macro)
dcfg = DistillConfig(rounds=2 if SMALL else 5, steps_per_round=128 if SMALL else 2048, num_envs=4)
history = distill_worker(config, best.macro, None, best.policy(), student, dcfg)
print("imitation loss per round:", [round(x, 4) for x in history["loss"]])
print("student success per round (while collecting):", history["success"])

# %%
fig, ax = plt.subplots(figsize=(5, 3))
ax.plot(range(1, len(history["loss"]) + 1), history["loss"], marker="o")
ax.set_xlabel("DAgger round")
ax.set_ylabel("imitation loss (MSE)")
ax.set_title(best.macro.label)
show(fig, OUT / "distill_loss.png")

# %% [markdown]
# ## Teacher and student on the same layouts
#
# `run_worker` runs a worker greedily `k` times from fresh layouts. At the small budget the student
# has seen a few hundred labels only; at the full budget it closes most of the teacher's gap.

# %%
teacher.config.k_start_states = config.k_start_states = 5
for name, who, cfg in (("teacher (state)", best, teacher.config), ("student (pixels)", student, config)):
    results = run_worker(cfg, who, best.macro, None, seed=123)
    print(f"{name:18s} success {sum(r[0] for r in results)}/{len(results)}")
