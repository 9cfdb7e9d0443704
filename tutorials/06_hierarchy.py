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
# # 6. The whole hierarchy from the command line: train, evaluate, read the tables
#
# The three commands (also installed as console scripts) are plain Python functions in
# `flatland_tools.cli`, so a notebook can call them with an argument list:
#
# * `flatland-train` = `train_main([...])`: writes a run directory (`config.json`,
#   `checkpoints/last.pt`, `metrics.csv`, `tensorboard/`, `sequence.json`, `summary.json`, `eval.json`).
# * `flatland-eval RUN_DIR` = `eval_main([...])`: writes `table1.md`, `table2.md`, `tables.json`,
#   `fig4_rewards.png`.
# * `flatland-play` = `play_main([...])`: the scripted oracle's episode (`episode.gif`,
#   `film_strip.png`, `report.json`).
#
# Profiles: `smoke` (seconds), `quick` (minutes to an hour on 2 cores), `paper` (the full budget).
# The small budget of this tutorial trains the `smoke` profile, which learns next to nothing:
# it shows the files and the tables, not a trained agent.

# %%
import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import csv
import json
import shutil

import matplotlib.pyplot as plt

from flatland_tools.cli import eval_main, play_main, train_main
from flatland_tools.report.media import film_strip  # noqa: F401  (what flatland-play uses for the strip)
from flatland_tools.report.notebook import show, tutorial_setup

SMALL, OUT = tutorial_setup("06_hierarchy")
PROFILE = "smoke" if SMALL else "quick"
EPISODES = 3 if SMALL else 50
RUN = OUT / f"run-{PROFILE}"
shutil.rmtree(RUN, ignore_errors=True)  # train_main refuses to overwrite a run without --resume


print("profile:", PROFILE)

# %% [markdown]
# ## Train
#
# `--inputs vision+proprio` is the paper's best setting. The run goes through the pipeline's
# stages (`stage.json` records them); interrupting (Ctrl-C) saves, and `--resume` continues from
# the stage where it stopped.

# %%
train_main(["--profile", PROFILE, "--inputs", "vision+proprio", "--seed", "0", "--out", str(RUN)])
print(sorted(p.name for p in RUN.iterdir()))
summary = json.loads((RUN / "summary.json").read_text())
print({k: summary[k] for k in ("iterations", "env_steps", "wall_s", "novel_states", "sequence")})

# %% [markdown]
# `metrics.csv` has one row per manager decision: the macro-step picked, the worker's success rate
# from the k start states, the manager's reward and the count of distinct abstract states.

# %%
with open(RUN / "metrics.csv", newline="") as fh:
    metrics = list(csv.DictReader(fh))
for row in metrics:
    print(
        f"{row['iteration']:>3s} {row['macro_step']:26s} success={float(row['worker_success']):.0%}"
        f" reward={float(row['reward']):+.2f} novel states={row['novel_states']} eps={float(row['epsilon']):.2f}"
    )

# %% [markdown]
# ## Evaluate on pymunk, and on PyBullet
#
# `flatland-eval` loads the checkpoint, takes the manager's greedy macro-step sequence and runs it
# with the learned workers on seeded layouts; the scripted oracle and a random policy run the T plan
# on the same layouts, and the paper's numbers stand beside ours. `--backend pybullet` evaluates
# the same (2D-trained) agent in the 3D engine.

# %%
EVAL = {"pymunk": OUT / "eval-pymunk", "pybullet": OUT / "eval-pybullet"}
eval_main([str(RUN), "--episodes", str(EPISODES), "--out", str(EVAL["pymunk"])])
eval_main([str(RUN), "--episodes", str(EPISODES), "--out", str(EVAL["pybullet"]), "--backend", "pybullet"])

# %% [markdown]
# ## Reading Tables 1 and 2
#
# * **Table 1**: success rate per sub-task (a sub-task counts only if every earlier one succeeded)
#   and overall.
# * **Table 2**: control steps (mean ± std over the successful episodes) per sub-task and overall.
#
# Rows are macro-steps: our learned agent's greedy sequence (left) against the oracle's T plan. The
# oracle plan has five macro-steps (the paper's 4th sub-task, "drag target", is "release right"
# followed by "target -> goal"), so read the paper column against the oracle's rows with that in
# mind.

# %%
for backend, folder in EVAL.items():
    print(f"### {backend}: Table 1\n" + (folder / "table1.md").read_text())
    print(f"### {backend}: Table 2\n" + (folder / "table2.md").read_text())
tables = json.loads((EVAL["pybullet"] / "tables.json").read_text())
print("overall success on PyBullet:", {k: v["overall_success"] for k, v in tables.items()})

# %% [markdown]
# `fig4_rewards.png` (the paper's Fig. 4) plots each learned worker's mean episode reward per
# training chunk, for the macro-steps of the greedy sequence.

# %%
fig, ax = plt.subplots(figsize=(7, 4))
ax.imshow(plt.imread(EVAL["pymunk"] / "fig4_rewards.png"))
ax.axis("off")
show(fig, OUT / "fig4_rewards_view.png")

# %% [markdown]
# ## The film strip: what a solved episode looks like
#
# `flatland-play` runs the scripted oracle's T plan once through `ManagerEnv` and writes a GIF and a
# film strip of 8 evenly spaced frames (the paper's Fig. 5), plus a report of steps per sub-task.

# %%
PLAY = OUT / "oracle-demo"
play_main(["--seed", "0", "--out", str(PLAY)])
report = json.loads((PLAY / "report.json").read_text())
fig, ax = plt.subplots(figsize=(12, 5))
ax.imshow(plt.imread(PLAY / "film_strip.png"))
ax.set_title(f"oracle T plan, seed 0: success={report['success']}, {report['total_steps']} control steps")
ax.axis("off")
show(fig, OUT / "film_strip_view.png")

# %% [markdown]
# ## Summary
#
# * `flatland-train` writes a resumable run directory; `flatland-eval` turns it into the paper's
#   tables and Fig. 4, on either backend; `flatland-play` shows the oracle's solution.
# * From the shell: `flatland-train --profile quick --out runs/q`, `flatland-eval runs/q --out evals/q`,
#   `flatland-eval runs/q --backend pybullet --out evals/q-3d`.
#
# Next: your own task from a scene file (tutorial 7).
