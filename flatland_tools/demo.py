"""Playing episodes for ``flatland-play``: the scripted oracle or a learned agent, filmed or watched.

A `Player` is who plays: a sequence of macro-steps and the worker that carries them out (None: the
scripted oracle). `play` runs it on seeded layouts (``seed + i``) in a `ManagerEnv`, the way
`flatland_tools.agents.hierarchy.evaluate.evaluate_sequence` does (macro-steps in order; the first that fails
ends the episode), and either writes each episode as a GIF or MP4 (with a film strip of the first)
or shows it live: a pygame window for pymunk, the PyBullet GUI for pybullet.
`oracle_demo` is the oracle's one filmed episode with its old outputs (``episode.gif``,
``film_strip.png``, ``report.json``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flatland_tools import runs
from flatland_tools.envs import ManagerEnv
from flatland_tools.macro_steps import MacroStep
from flatland_tools.oracle import t_tool_subtasks
from flatland_tools.report.media import film_strip, write_animation, write_png

if TYPE_CHECKING:
    from flatland_tools.agents.hierarchy.trainer import HRLTrainer

RENDERS = ("human", "gif", "mp4")
CAMERAS = ("schematic", "native")
GIF_FPS = 10.0
"""GIFs show every second control step at this rate: twice real time (a control step is 0.1 s)."""
MP4_FPS = 20.0
"""MP4s show every control step at this rate: twice real time, as smooth as the physics."""


class WindowClosed(Exception):
    """The user closed the live window."""


@dataclass
class Player:
    """Who plays: the macro-steps in order, the worker that carries them out, and the env it needs."""

    name: str
    scene: str
    backend: str
    inputs: str
    sequence: list[MacroStep]
    worker: Any
    """A `WorkerPolicy`; None: the scripted oracle."""
    max_worker_steps: int
    """Control steps a macro-step may take."""
    groups: list[tuple[str, list[int]]]
    """Sub-task names and the indices of their macro-steps in `sequence`."""
    control_dt: float = 0.1
    """Seconds per control step of the scene."""


def oracle_player(scene: str, backend: str) -> Player:
    """The scripted oracle on the T plan of `scene` (300 control steps per macro-step at most)."""
    from flatland_tools.spec import resolve_scene

    spec = resolve_scene(scene)
    subtasks = t_tool_subtasks(spec)
    sequence = [m for _, steps in subtasks for m in steps]
    groups, start = [], 0
    for name, steps in subtasks:
        groups.append((name, list(range(start, start + len(steps)))))
        start += len(steps)
    return Player("scripted oracle", scene, backend, "state", sequence, None, 300, groups, spec.physics.control_dt)


def agent_player(trainer: HRLTrainer, name: str, backend: str | None = None) -> Player:
    """A trained hierarchy (`HRLTrainer`): its sequence, run by its learned workers; `backend`
    (default: the one it trained on) may differ (zero-shot transfer)."""
    from flatland_tools.agents.hierarchy.evaluate import LearnedWorker, subtask_groups
    from flatland_tools.spec import resolve_scene

    config = trainer.config
    sequence = trainer.sequence()
    worker = LearnedWorker(trainer.workers, config.frame_stack, trainer.worker_key)
    groups = [(" + ".join(sequence[i].label for i in g), g) for g in subtask_groups(sequence)]
    dt = resolve_scene(config.scene).physics.control_dt
    backend = backend or config.backend
    return Player(name, config.scene, backend, config.inputs, sequence, worker, config.worker_max_steps, groups, dt)


def make_env(player: Player, camera: str = "schematic", human: bool = False) -> ManagerEnv:
    """`player`'s `ManagerEnv`; `human`: a live pygame window (pymunk) or the PyBullet GUI (pybullet)."""
    window = human and player.backend != "pybullet"
    return ManagerEnv(
        scene=player.scene,
        backend=player.backend,
        inputs=player.inputs,
        camera=camera,
        render_mode="human" if window else None,
        backend_options={"gui": True} if human and player.backend == "pybullet" else None,
        worker=player.worker,
        max_worker_steps=player.max_worker_steps,
        max_macro_steps=max(1, len(player.sequence)),
    )


def play_episode(
    env: ManagerEnv, player: Player, seed: int, on_start: Callable[[], None] | None = None
) -> dict[str, Any]:
    """One episode on layout `seed` (`on_start()` right after the reset, e.g. to film the layout):
    ``seed``, ``success``, ``steps`` (control steps, 0.1 s each), ``macro_steps`` (label, success,
    steps of each one run) and ``sub_tasks`` (name, success, steps of each one reached)."""
    env.reset(seed=seed)
    if on_start is not None:
        on_start()
    index = {m: i for i, m in enumerate(env.macro_steps)}
    record: list[dict[str, Any]] = []
    blew_up = False
    for macro in player.sequence:
        _, _, terminated, truncated, info = env.step(index[macro])
        record.append({"macro_step": macro.label, "success": info["macro_success"], "steps": info["primitive_steps"]})
        if "physics_error" in info:  # the physics blew up: the episode fails there
            record[-1]["physics_error"] = info["physics_error"]
            blew_up = True
        if terminated or truncated or not info["macro_success"]:
            break
    return {
        "seed": seed,
        "success": not blew_up and env.world.target_in_goal(),
        "steps": sum(r["steps"] for r in record),
        "macro_steps": record,
        "sub_tasks": _sub_tasks(player.groups, record),
    }


def _sub_tasks(groups: list[tuple[str, list[int]]], record: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Name, success and control steps of each sub-task the episode reached (`record` in sequence order)."""
    out = []
    for name, members in groups:
        ran = [record[i] for i in members if i < len(record)]
        if not ran:
            break
        ok = len(ran) == len(members) and all(r["success"] for r in ran)
        out.append({"sub_task": name, "success": ok, "steps": sum(r["steps"] for r in ran)})
        if not ok:
            break
    return out


def frame_source(env: ManagerEnv, camera: str) -> Callable[[], np.ndarray]:
    """A function that films `env`'s world now, (H, W, 3) uint8 at the scene's render size: the
    schematic renderer, or (``camera="native"``, pybullet only) the engine's own camera."""
    spec = env.spec_scene
    if camera == "native":
        backend = env.world.backend
        return lambda: backend.render_native(spec.render.width, spec.render.height)
    from flatland_tools.render import SchematicRenderer

    renderer = SchematicRenderer(spec)
    return lambda: renderer.render(env.world.body_poses())


def _window_watch(env: ManagerEnv, player: Player) -> Callable[[], None]:
    """A frame hook for live play: stop on a closed window; pace the PyBullet GUI to real time
    (the pygame window paces itself at the env's ``render_fps``)."""
    import pygame

    if player.backend != "pybullet":

        def check_window() -> None:
            if pygame.display.get_init() and pygame.event.peek(pygame.QUIT):
                raise WindowClosed

        return check_window
    backend, dt = env.world.backend, env.spec_scene.physics.control_dt
    clock = {"next": time.monotonic()}

    def pace() -> None:
        if not backend.gui_open():
            raise WindowClosed
        clock["next"] = max(clock["next"] + dt, time.monotonic() - dt)
        time.sleep(max(0.0, clock["next"] - time.monotonic()))

    return pace


def play(
    player: Player,
    episodes: int,
    seed: int,
    camera: str = "schematic",
    render: str = "gif",
    out: Path | None = None,
    on_episode: Callable[[int, dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Play `episodes` episodes on layouts ``seed + i``; `render` ``"gif"``/``"mp4"``: write
    ``out/episode_<i>.<ext>``, ``out/film_strip.png`` (the first episode) and ``out/report.json``;
    ``"human"``: show them live and write nothing. `on_episode(i, result)` after each. Returns the report."""
    if render not in RENDERS:
        raise ValueError(f"render must be one of {list(RENDERS)}, got {render!r}")
    human = render == "human"
    env = make_env(player, camera, human)
    results: list[dict[str, Any]] = []
    try:
        watch = _window_watch(env, player) if human else None
        grab = None if human else frame_source(env, camera)
        for i in range(episodes):
            frames: list[np.ndarray] = []
            if grab is None:  # live: the window shows the layout, then every control step
                env.frame_hook, on_start = watch, env.render
            else:  # filmed: the layout, then every control step
                env.frame_hook = on_start = lambda grab=grab, frames=frames: frames.append(grab())
            result = _live_or_filmed(env, player, seed + i, on_start, human)
            results.append(result)
            if out is not None and grab is not None:
                _write_episode(frames, out, i, render, first=i == 0)
            if on_episode is not None:
                on_episode(i, result)
    finally:
        env.close()
    report = summary(player, camera, render, seed, results)
    if out is not None and not human:
        runs.write_json(out / "report.json", report)
    return report


def _live_or_filmed(
    env: ManagerEnv, player: Player, seed: int, on_start: Callable[[], None], human: bool
) -> dict[str, Any]:
    """`play_episode`; live on pybullet, an engine error after the user closed the GUI is `WindowClosed`."""
    try:
        return play_episode(env, player, seed, on_start)
    except Exception as exc:
        backend = env.world.backend
        if human and hasattr(backend, "gui_open") and not backend.gui_open():
            raise WindowClosed from exc
        raise


def _write_episode(frames: list[np.ndarray], out: Path, index: int, render: str, first: bool) -> None:
    """``episode_<index>.gif`` (every second frame at `GIF_FPS`) or ``.mp4`` (every frame at `MP4_FPS`)."""
    if render == "gif":
        write_animation(frames[::2], out / f"episode_{index}.gif", fps=GIF_FPS)
    else:
        write_animation(frames, out / f"episode_{index}.mp4", fps=MP4_FPS)
    if first:
        write_png(film_strip(frames, count=8, columns=4), out / "film_strip.png")


def summary(player: Player, camera: str, render: str, seed: int, results: list[dict[str, Any]]) -> dict[str, Any]:
    """The report of a `play`: who played where, each episode, and the success rate and mean steps."""
    wins = [r for r in results if r["success"]]
    return {
        "player": player.name,
        "scene": player.scene,
        "backend": player.backend,
        "inputs": player.inputs,
        "camera": camera,
        "render": render,
        "first_seed": seed,
        "sequence": [m.label for m in player.sequence],
        "episodes": results,
        "successes": len(wins),
        "success_rate": len(wins) / len(results) if results else None,
        "mean_steps_of_successes": float(np.mean([r["steps"] for r in wins])) if wins else None,
    }


def oracle_demo(scene: str, backend: str, seed: int, out: Path) -> dict[str, Any]:
    """Run the oracle's T plan once on layout `seed`; write ``episode.gif``, ``film_strip.png`` and
    ``report.json`` into `out`. Returns the report (scene, backend, seed, success, sub-tasks, steps)."""
    player = oracle_player(scene, backend)
    env = make_env(player)
    frames: list[np.ndarray] = []
    try:
        grab = frame_source(env, "schematic")
        env.frame_hook = lambda: frames.append(grab())
        result = play_episode(env, player, seed, env.frame_hook)
        name = env.spec_scene.name
    finally:
        env.close()
    report = {
        "scene": name,
        "backend": backend,
        "seed": seed,
        "success": result["success"],
        "sub_tasks": result["sub_tasks"],
        "total_steps": result["steps"],
    }
    out.mkdir(parents=True, exist_ok=True)
    write_animation(frames[::2], out / "episode.gif", fps=GIF_FPS)
    write_png(film_strip(frames, count=8, columns=4), out / "film_strip.png")
    runs.write_json(out / "report.json", report)
    return report
