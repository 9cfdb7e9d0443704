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
# # 1. The scene spec: describe a world once, in plain data
#
# Everything in `flatland_tools` starts from a **scene spec**: frozen dataclasses in SI units
# (metres, kilograms, radians) that say where the arms, the tools (sticks) and the red target are,
# which magnets weld to which, and how the physics and the pictures look. No physics engine appears
# in a spec; both backends (pymunk in 2D, PyBullet in 3D) compile the same spec.
#
# In this tutorial you will
#
# 1. build the paper's scene (Li & Choe, Fig. 1) and read its fields,
# 2. change it with `dataclasses.replace` (a longer tool, the target elsewhere),
# 3. save and load it as JSON and TOML,
# 4. draw it with the schematic renderer,
# 5. watch a magnet weld a tool to a hand, and release it.
#
# Budget: set `FLATLAND_TUTORIAL_BUDGET=small` for a quick run (CI); pictures go to
# `FLATLAND_TUTORIAL_OUT` (default `tutorials/_out/`).

# %%
import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # pygame draws offscreen, no window needed

import dataclasses

import matplotlib.pyplot as plt
import numpy as np

from flatland_tools.report.notebook import show, tutorial_setup

SMALL, OUT = tutorial_setup("01_scene_spec")


# %% [markdown]
# ## The paper's scene
#
# `paper_t_tool()` returns a `SceneSpec`: two 3-joint arms standing on the bottom wall, a
# two-magnet **stem** on the left, a three-magnet **crossbar** on the right (magnets at both ends
# and in the middle) and the target near the top wall, out of reach of a bare hand.

# %%
from flatland_tools.spec import paper_t_tool

spec = paper_t_tool()
print("arena (m):", spec.arena.width, "x", spec.arena.height)
for arm in spec.arms:
    print(f"arm {arm.name:5s} base={arm.base} links={arm.link_lengths} reach={arm.reach:.2f} m")
for tool in spec.tools:
    print(f"tool {tool.name:8s} length={tool.length} at {tool.position} magnets at {tool.magnets} of its length")
print("target at", spec.target.position, "size", spec.target.size, "| goal band: y <", spec.goal.y_max)

# %% [markdown]
# Every field is validated when the spec is built. An invalid value raises `SpecError` naming the
# field path and the valid range, so mistakes in scene files are caught before any physics runs:

# %%
from flatland_tools.spec import SpecError

try:
    dataclasses.replace(spec.tools[0], length=-1.0)
except SpecError as err:
    print("SpecError:", err)

# %% [markdown]
# ## Changing a scene
#
# Specs are frozen, so you change them by making a new one with `dataclasses.replace`. Here the
# crossbar gets 10 cm longer and the target moves to the left of the arena. The new spec is
# validated again (a target outside the arena would be refused).

# %%
crossbar = spec.tool("crossbar")
longer = dataclasses.replace(crossbar, length=crossbar.length + 0.10)
moved_target = dataclasses.replace(spec.target, position=(0.40, 0.95))
variant = dataclasses.replace(
    spec,
    name="longer_crossbar",
    tools=(spec.tool("stem"), longer),
    target=moved_target,
)
print(variant.name, "| crossbar length:", variant.tool("crossbar").length, "| target:", variant.target.position)

# %% [markdown]
# ## Saving and loading: JSON and TOML
#
# `save(spec, path)` picks the format from the suffix and writes atomically; `load(path)` reads it
# back. Floats are written exactly, so a round trip gives back an *equal* spec. Every file carries a
# `schema_version`. TOML is the friendlier format to edit by hand.

# %%
from flatland_tools.spec import load, save

json_path = save(variant, OUT / "longer_crossbar.json")
toml_path = save(variant, OUT / "longer_crossbar.toml")
assert load(json_path) == variant and load(toml_path) == variant
print("round trips are exact")
print("\n".join(toml_path.read_text().splitlines()[:24]))

# %% [markdown]
# ## Drawing a scene
#
# The `SchematicRenderer` draws any set of body poses as a top-down RGB image (pygame, offscreen).
# It needs only the spec and the poses, so it draws the same picture for either physics backend.
# Arms are blue, tools green, the target red, magnets yellow and the goal band light grey.
#
# Poses come from a `World` (the engine-agnostic layer over a backend; more in tutorial 2).

# %%
from flatland_tools.render import SchematicRenderer
from flatland_tools.world import World

images = {}
for s in (spec, variant):
    world = World(s, "pymunk")
    images[s.name] = SchematicRenderer(s, 540, 330).render(world.body_poses())
    world.close()

fig, axes = plt.subplots(1, 2, figsize=(12, 4))
for ax, (name, image) in zip(axes, images.items(), strict=True):
    ax.imshow(image)
    ax.set_title(name)
    ax.axis("off")
show(fig, OUT / "scenes.png")

# %% [markdown]
# ## What the magnets do
#
# The paper's "special joints" are magnets. When two *compatible* magnets touch (a hand and a tool
# magnet, or magnets of two different tools), the `World` welds the two bodies at their current
# relative pose. Only a release (a macro-step, or `world.release(arm)`) removes a hand's weld.
#
# To see it, place the crossbar so that its first magnet (`crossbar.0`) sits exactly on the right
# hand. Tool poses at reset come from a `Layout` (name -> (x, y, angle)); the arms start at their
# initial angles, whose hand position the forward kinematics in `flatland_tools.spec.kinematics`
# gives us.

# %%
from flatland_tools.spec import Layout, nominal_layout
from flatland_tools.spec.kinematics import hand_position

world = World(spec, "pymunk")
arm = spec.arm("right")
hand = hand_position(arm, np.asarray(arm.initial_angles))
heading = float(np.sum(arm.initial_angles))  # the hand link's absolute angle
axis = np.array([np.cos(heading), np.sin(heading)])
# crossbar.0 sits at -0.5 * length along the tool's axis: put the tool's centre half a length further on
centre = hand + 0.5 * crossbar.length * axis
poses = dict(nominal_layout(spec).poses)
poses["crossbar"] = (float(centre[0]), float(centre[1]), heading)
world.reset(Layout(poses))
print("welds before stepping:", world.connections())

made = world.step(np.zeros(world.n_joints))  # one control step (0.1 s) with zero joint commands
print("welds made by the first step:", made)
print("the right hand holds:", world.held_by("right"))

# %% [markdown]
# Now the crossbar moves with the hand. Drive the right elbow (joint 4 of 6: the left arm's three
# joints come first) and the tool swings along; then release it and move on: the tool stays behind.

# %%
renderer = SchematicRenderer(spec, 360, 220)
frames = [("welded", renderer.render(world.body_poses()))]
swing = np.array([0, 0, 0, 0, 1.0, 0])
for _ in range(6):
    world.step(swing)
frames.append(("elbow turned: the tool follows", renderer.render(world.body_poses())))
print(
    "gap hand <-> crossbar.0 while welded (m):",
    np.linalg.norm(world.salient_position("right.hand") - world.salient_position("crossbar.0")),
)
print("released:", world.release("right"))
for _ in range(6):
    world.step(-swing)
frames.append(("released, elbow back: the tool stays", renderer.render(world.body_poses())))
print("welds now:", world.connections())
world.close()

fig, axes = plt.subplots(1, 3, figsize=(15, 3.5))
for ax, (title, image) in zip(axes, frames, strict=True):
    ax.imshow(image)
    ax.set_title(title)
    ax.axis("off")
show(fig, OUT / "magnet_weld_and_release.png")

# %% [markdown]
# ## Summary
#
# * A `SceneSpec` is validated plain data; change it with `dataclasses.replace`.
# * `save`/`load` round-trip it exactly through JSON or TOML.
# * `SchematicRenderer` turns poses into pictures, independent of the engine.
# * Touching compatible magnets weld; `world.release(arm)` lets go.
#
# Next: the same scene on two physics engines (tutorial 2).
