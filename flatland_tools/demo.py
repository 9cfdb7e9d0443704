"""The oracle demo behind ``flatland-play``: one episode of the scripted T plan, with media."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from flatland_tools import runs
from flatland_tools.envs import ManagerEnv
from flatland_tools.oracle import t_tool_subtasks
from flatland_tools.report.media import film_strip, write_animation, write_png


def oracle_demo(scene: str, backend: str, seed: int, out: Path) -> dict[str, Any]:
    """Run the T plan once in a `ManagerEnv` driven by the oracle; write ``episode.gif``,
    ``film_strip.png`` and ``report.json`` into `out`. Returns the report."""
    env = ManagerEnv(scene=scene, backend=backend, render_mode="rgb_array", inputs="state")
    env.reset(seed=seed)
    frames = [env.render()]
    env.frame_hook = lambda: frames.append(env.render())
    index = {m: i for i, m in enumerate(env.macro_steps)}
    subtasks, over = [], False
    for name, steps in t_tool_subtasks(env.spec_scene):
        taken, ok = 0, True
        for macro in steps:
            _, _, terminated, truncated, info = env.step(index[macro])
            taken += info["primitive_steps"]
            ok = ok and info["macro_success"]
            over = terminated or truncated
            if over or not ok:
                break
        subtasks.append({"sub_task": name, "success": ok, "steps": taken})
        if over or not ok:
            break
    report = {
        "scene": env.spec_scene.name,
        "backend": backend,
        "seed": seed,
        "success": env.world.target_in_goal(),
        "sub_tasks": subtasks,
        "total_steps": sum(s["steps"] for s in subtasks),
    }
    env.close()
    out.mkdir(parents=True, exist_ok=True)
    write_animation(frames[::2], out / "episode.gif", fps=10)
    write_png(film_strip(frames, count=8, columns=4), out / "film_strip.png")
    runs.write_json(out / "report.json", report)
    return report
