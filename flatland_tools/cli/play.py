"""``flatland-play`` (watch the scripted oracle or a trained agent) and ``flatland-eval`` (`flatland_tools.report`)."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from flatland_tools.cli.common import BACKENDS, check_scene, fail
from flatland_tools.spec.layout_ranges import TEST

if TYPE_CHECKING:
    from flatland_tools.agents.hierarchy.trainer import HRLTrainer
    from flatland_tools.demo import Player

PRETRAINED = "pretrained"
NO_DISPLAY_DRIVERS = ("dummy",)
"""SDL video drivers that show nothing (``SDL_VIDEODRIVER``)."""
PLAY_DESCRIPTION = """\
Watch an agent build the T and drag the target home: the scripted oracle (without --agent), a
trained run (--agent RUN_DIR) or the small agent shipped with the package (--agent pretrained).
Episode i plays layout --seed + i. --render human shows it live (a pygame window for pymunk, the
PyBullet GUI for pybullet); gif and mp4 write one video per episode, a film strip of the first and
report.json into --out. Per episode it prints success and control steps (0.1 s each), then a summary.
"""
PLAY_EXAMPLES = """\
examples:
  flatland-play                                        the oracle, one GIF in runs/oracle-demo
  flatland-play --agent pretrained --render gif        the shipped agent, runs/play-pretrained/episode_0.gif
  flatland-play --agent runs/s0s --episodes 5 --render mp4
  flatland-play --agent pretrained --backend pybullet --render human      (the PyBullet GUI)
"""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="flatland-play",
        description=PLAY_DESCRIPTION,
        epilog=PLAY_EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--agent",
        default=None,
        metavar="RUN_DIR|pretrained",
        help="who plays: a flatland-train run directory (its final agent), 'pretrained' (the agent shipped "
        "with the package) or a pretrained-agent .pt file; default: the scripted oracle",
    )
    p.add_argument(
        "--backend",
        choices=BACKENDS,
        default=None,
        help="physics: pymunk (2D) or pybullet (3D); default: the agent's own (pymunk for the oracle)",
    )
    p.add_argument(
        "--camera",
        choices=("schematic", "native"),
        default=None,
        help="what films the episodes (and what pixel agents see): the schematic top-down renderer, or "
        "PyBullet's own camera (native, needs --backend pybullet); default: the camera the agent was "
        "trained on where the backend has it, else schematic",
    )
    p.add_argument(
        "--render",
        choices=("human", "gif", "mp4"),
        default="gif",
        help="human: show the episodes live (needs a display); gif or mp4: write --out/episode_<i>.gif|mp4 "
        "at twice real time; default gif",
    )
    p.add_argument("--episodes", type=int, default=1, metavar="N", help="episodes to play (default 1)")
    p.add_argument(
        "--seed",
        type=int,
        default=TEST.seed(0),
        metavar="S",
        help=f"episode i plays layout S + i (default {TEST.seed(0)}: the test layouts, which no training reads)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help="folder for the videos, film_strip.png and report.json (default runs/oracle-demo for the oracle, "
        "runs/play-<run name> for an agent; --render human writes nothing); the oracle's one-episode GIF keeps "
        "its name DIR/episode.gif",
    )
    p.add_argument(
        "--scene",
        default=None,
        help="the oracle's scene: a preset name or a .json/.toml scene file (default paper_t_tool); an agent "
        "plays the scene it was trained on",
    )
    return p


def play_main(argv: list[str] | None = None) -> None:
    """``flatland-play``: watch the scripted oracle or a trained agent (see ``--help``)."""
    args = _parser().parse_args(argv)
    _check_args(args)
    player = _player(args)
    out = None if args.render == "human" else _out_dir(args, player)
    if args.render == "human":
        _use_display(player.backend)
    try:
        _run(args, player, out)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        raise SystemExit(130) from None


def _check_args(args: argparse.Namespace) -> None:
    """Exit 2 naming the flag for values that cannot work, before anything is loaded."""
    if args.episodes < 1:
        fail(f"--episodes must be at least 1, got {args.episodes}")
    if args.seed < 0:
        fail(f"--seed must be 0 or more (layout seeds are non-negative), got {args.seed}")
    if args.agent is not None and args.scene is not None:
        fail(f"--scene is for the oracle; --agent {args.agent} plays the scene it was trained on (drop --scene)")
    if args.agent is None:
        check_scene(args.scene or "paper_t_tool")
        if args.camera == "native" and (args.backend or "pymunk") != "pybullet":
            fail("--camera native needs --backend pybullet (PyBullet's camera); use --camera schematic for pymunk")
    if args.render == "human":
        problem = display_problem()
        if problem is not None:
            fail(f"--render human needs a display, but {problem}; use --render gif or --render mp4 to write videos")


def _player(args: argparse.Namespace) -> Player:
    """The `Player` of the flags: the oracle, a run's agent or a pretrained one (exit 2 if it cannot load)."""
    from flatland_tools.demo import agent_player, oracle_player

    if args.agent is None:
        args.camera = args.camera or "schematic"
        return oracle_player(args.scene or "paper_t_tool", args.backend or "pymunk")
    trainer, name = _load_agent(args.agent)
    backend = args.backend or trainer.config.backend
    trained = trainer.config.image_camera()
    args.camera = args.camera or (trained if trained != "native" or backend == "pybullet" else "schematic")
    if args.camera == "native" and backend != "pybullet":
        fail(f"--camera native needs --backend pybullet, but --agent {args.agent} would play on {backend}")
    return agent_player(trainer, name, backend)


def _load_agent(agent: str) -> tuple[HRLTrainer, str]:
    """The `HRLTrainer` and display name of ``--agent`` (``pretrained``, a pretrained .pt file or a run)."""
    from flatland_tools.pretrained import AGENT, load_pretrained

    path = AGENT if agent == PRETRAINED else Path(agent)
    try:
        if agent == PRETRAINED or (path.suffix == ".pt" and path.is_file()):
            return load_pretrained(path), "pretrained" if agent == PRETRAINED else path.stem
        return load_run_agent(path), path.name
    except (ValueError, KeyError, TypeError, AttributeError, IndexError, RuntimeError) as exc:
        what = "a flatland-train run directory, 'pretrained' or a pretrained-agent .pt file"
        fail(f"--agent {agent}: {exc} (--agent takes {what})")


def load_run_agent(run_dir: Path) -> HRLTrainer:
    """The final agent (`HRLTrainer`) of a hierarchical run, playing the run's own copy of its scene;
    ``RunDirError``/``ValueError`` say what is wrong."""
    from flatland_tools import runs
    from flatland_tools.agents.flat import is_flat_run
    from flatland_tools.agents.hierarchy.checkpoint import load_trainer

    if not run_dir.is_dir():
        raise runs.RunDirError(f"run directory {run_dir} does not exist")
    state = runs.load_checkpoint(run_dir)
    if is_flat_run(run_dir, state):
        raise ValueError(f"{run_dir} is a flat-baseline run; flatland-play plays hierarchical runs")
    trainer = load_trainer(state, f"checkpoint {run_dir / runs.CHECKPOINT}", device="auto")  # a GPU run plays anywhere
    trainer.config.scene = runs.run_scene(run_dir, trainer.config.scene, warn=lambda m: print(m, file=sys.stderr))
    return trainer


def _out_dir(args: argparse.Namespace, player: Player) -> Path:
    """``--out``, or its default; exit 2 if it lies inside the agent's run directory."""
    if args.agent is None:
        return args.out or Path("runs/oracle-demo")
    out = args.out or Path("runs") / f"play-{Path(args.agent).stem if args.agent != PRETRAINED else PRETRAINED}"
    run_dir = Path(args.agent)
    if run_dir.is_dir() and (out.resolve() == run_dir.resolve() or run_dir.resolve() in out.resolve().parents):
        fail(f"--out {out} is inside run directory {run_dir}; flatland-play never writes into a run")
    return out


def display_problem() -> str | None:
    """Why no window can open here (None if one can): ``SDL_VIDEODRIVER=dummy`` set by the user, or
    (on Linux and other X11/Wayland systems) neither ``DISPLAY`` nor ``WAYLAND_DISPLAY`` set."""
    driver = _user_sdl_driver()
    if driver in NO_DISPLAY_DRIVERS:
        return f"SDL_VIDEODRIVER={driver} turns the display off"
    if sys.platform not in ("darwin", "win32", "cygwin") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        return "there is no display here (DISPLAY and WAYLAND_DISPLAY are unset)"
    return None


def _user_sdl_driver() -> str | None:
    """The user's ``SDL_VIDEODRIVER``. `flatland_tools.cli` defaults it to ``dummy`` for offscreen
    rendering; it keeps the user's own value in ``USER_SDL_VIDEODRIVER`` when it has one, else a
    ``dummy`` here is taken for that default."""
    from flatland_tools import cli

    if hasattr(cli, "USER_SDL_VIDEODRIVER"):
        return cli.USER_SDL_VIDEODRIVER
    driver = os.environ.get("SDL_VIDEODRIVER")
    return None if driver == "dummy" else driver


def _use_display(backend: str) -> None:
    """Give pygame the user's video driver back (the CLI's offscreen default shows no window)."""
    if backend == "pybullet":
        return
    driver = _user_sdl_driver()
    if driver is None:
        os.environ.pop("SDL_VIDEODRIVER", None)
    else:
        os.environ["SDL_VIDEODRIVER"] = driver


def _run(args: argparse.Namespace, player: Player, out: Path | None) -> None:
    """Play, printing one line per episode and a summary; exit 2 for what the flags ask but this
    machine cannot do (a missing package)."""
    from flatland_tools.demo import WindowClosed, oracle_demo, play

    def report(i: int, result: dict[str, Any]) -> None:
        print(episode_line(i, result, player.control_dt), flush=True)

    try:
        if args.agent is None and args.render == "gif" and args.episodes == 1:  # the oracle's old outputs
            result = oracle_demo(player.scene, player.backend, args.seed, out)
            results = [{**result, "steps": result["total_steps"]}]
            report(0, results[0])
        else:
            results = play(player, args.episodes, args.seed, args.camera, args.render, out, report)["episodes"]
    except WindowClosed:
        print("window closed", file=sys.stderr)
        return
    except ModuleNotFoundError as exc:
        fail(str(exc))
    print(summary_line(player.name, results, args.seed, player.control_dt, out))


def episode_line(index: int, result: dict[str, Any], control_dt: float) -> str:
    """``episode 0 (layout 1500000000): success in 412 steps (41.2 s)``, or the sub-task that failed;
    `control_dt`: seconds per control step."""
    head = f"episode {index} (layout {result['seed']}): "
    steps = int(result["steps"])
    if result["success"]:
        return head + f"success in {steps} steps ({steps * control_dt:.1f} s)"
    failed = [t["sub_task"] for t in result.get("sub_tasks", []) if not t["success"]]
    where = f" at {failed[-1]!r}" if failed else ""
    return head + f"failure{where} after {steps} steps ({steps * control_dt:.1f} s)"


def summary_line(name: str, results: list[dict[str, Any]], seed: int, control_dt: float, out: Path | None) -> str:
    """``pretrained: 3/5 episodes succeeded (60%) on layouts S..S+4, mean 400 steps (40.0 s) per
    success; wrote DIR``."""
    wins = [int(r["steps"]) for r in results if r["success"]]
    n = len(results)
    line = f"{name}: {len(wins)}/{n} episodes succeeded ({len(wins) / n:.0%}) on layouts {seed}..{seed + n - 1}"
    if wins:
        mean = sum(wins) / len(wins)
        line += f", mean {mean:.0f} steps ({mean * control_dt:.1f} s) per success"
    return line + (f"; wrote {out}" if out is not None else "")


def eval_main(argv: list[str] | None = None) -> None:
    """``flatland-eval``: evaluate run directories (see ``--help``)."""
    from flatland_tools.report.evaluate_cli import main

    main(argv)
