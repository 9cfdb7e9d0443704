"""Wall-clock of N seeds run one after another with ``flatland-train`` beside the same N seeds as
one ``flatland-sweep`` (Ray Tune, one trial per seed, run side by side), on the same machine, one
measurement after the other (issue 16).

Both phases run the same command line for each seed (``--profile``, ``--inputs``, ``--seed``, one
CPU each) and end with the same table: ``flatland-eval`` over the runs on the profile's test
layouts (the sequential phase runs it by hand, as the sweep does). The sweep adds Ray's start and
Tune's bookkeeping. Reported per phase: the wall-clock of the whole phase (s), the time until the
last run had finished training (s, before the table), each run's own ``summary.json`` wall_s
(the time inside its stages) and env steps, and each run's test success, which must agree between
the phases (the runs are seeded, so a sweep must not change what a seed learns). The load average
before each phase is recorded: run it on an otherwise quiet machine.

    .venv/bin/python benchmarks/sweep_wallclock.py [--seeds 0-1] [--profile quick] [--inputs state]
        [--out benchmarks/out/sweep_wallclock] [--first sequential|sweep]

Writes ``OUT/result.json`` and prints a table; ``OUT/sequential/`` and ``OUT/sweep/`` keep the runs.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from flatland_tools.runs import write_json
from flatland_tools.sweep.plan import parse_seeds

TRAIN = "from flatland_tools.cli import train_main; import sys; train_main(sys.argv[1:])"
EVAL = "from flatland_tools.cli import eval_main; import sys; eval_main(sys.argv[1:])"
SWEEP = "from flatland_tools.cli import sweep_main; import sys; sweep_main(sys.argv[1:])"


def _run(command: list[str], log: Path) -> float:
    """Run `command` (output to `log`), return its wall-clock in seconds (s); stop on failure."""
    log.parent.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    with log.open("wb") as fh:
        code = subprocess.run(command, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL).returncode
    wall = time.perf_counter() - start
    if code != 0:
        sys.exit(f"{' '.join(command[3:])} exited with code {code}; see {log}")
    return wall


def _run_info(run_dir: Path) -> dict[str, Any]:
    summary = json.loads((run_dir / "summary.json").read_text())
    return {k: summary.get(k) for k in ("wall_s", "env_steps", "test_success", "iterations")}


def sequential(seeds: list[int], args: argparse.Namespace, out: Path) -> dict[str, Any]:
    """Each seed's ``flatland-train``, one after the other."""
    from flatland_tools.agents.profiles import profile_config

    flags = ["--profile", args.profile, "--inputs", args.inputs]
    load, start, runs = os.getloadavg()[0], time.perf_counter(), {}
    for seed in seeds:
        run_dir = out / f"s{seed}"
        command = [sys.executable, "-c", TRAIN, *flags, "--seed", str(seed), "--out", str(run_dir)]
        runs[f"s{seed}"] = {"process_wall_s": round(_run(command, out / f"s{seed}.log"), 1), **_run_info(run_dir)}
    trained = time.perf_counter() - start
    episodes = profile_config(args.profile).pipeline.test_episodes  # what flatland-sweep's table uses
    table = [sys.executable, "-c", EVAL, *(str(out / k) for k in runs), "--episodes", str(episodes)]
    _run([*table, "--no-baselines", "--out", str(out / "eval")], out / "eval.log")
    wall = time.perf_counter() - start
    return {"wall_s": round(wall, 1), "trained_s": round(trained, 1), "load_before": load, "runs": runs}


def sweep(seeds: list[int], args: argparse.Namespace, out: Path) -> dict[str, Any]:
    """The same seeds as one ``flatland-sweep`` (local Ray with this machine's cores)."""
    text = ",".join(str(s) for s in seeds)
    command = [sys.executable, "-c", SWEEP, "--seeds", text, "--profile", args.profile, "--inputs", args.inputs]
    load, started = os.getloadavg()[0], time.time()
    wall = _run([*command, "--out", str(out)], out.parent / "sweep.log")
    runs = {f"s{s}": _run_info(out / "trials" / f"s{s}") for s in seeds}
    ended = [
        time.mktime(time.strptime(r["ended"], "%Y-%m-%d %H:%M:%S"))
        for path in (out / "attempts").glob("*.json")
        for r in json.loads(path.read_text())
        if r.get("ended")
    ]
    trained = max(ended) - started if ended else None  # attempts record whole seconds
    return {"wall_s": round(wall, 1), "trained_s": trained, "load_before": load, "runs": runs}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", default="0-1", help="seeds, as flatland-sweep --seeds (default 0-1)")
    p.add_argument("--profile", default="quick")
    p.add_argument("--inputs", default="state")
    p.add_argument("--out", type=Path, default=Path("benchmarks/out/sweep_wallclock"))
    p.add_argument("--first", choices=("sequential", "sweep"), default="sequential", help="which phase runs first")
    args = p.parse_args()
    seeds = parse_seeds(args.seeds)
    out = args.out.resolve()
    for sub in ("sequential", "sweep", "sequential.log", "sweep.log"):
        path = out / sub
        shutil.rmtree(path) if path.is_dir() else path.unlink(missing_ok=True)
    phases = {
        "sequential": lambda: sequential(seeds, args, out / "sequential"),
        "sweep": lambda: sweep(seeds, args, out / "sweep"),
    }
    order = [args.first, *(k for k in phases if k != args.first)]
    result: dict[str, Any] = {
        "seeds": seeds,
        "profile": args.profile,
        "inputs": args.inputs,
        "cpus": os.cpu_count(),
        "order": order,
    }
    for name in order:
        print(f"{name} ...", flush=True)
        result[name] = phases[name]()
    seq, swp = result["sequential"], result["sweep"]
    result["speedup"] = round(seq["wall_s"] / swp["wall_s"], 2)
    result["same_test_success"] = all(
        seq["runs"][k]["test_success"] == swp["runs"][k]["test_success"] for k in seq["runs"]
    )
    write_json(out / "result.json", result)
    print(
        "\n| phase | wall-clock (s) | trained by (s) | load before | per run: stages wall_s, env steps, test success |"
    )
    print("|---|---|---|---|---|")
    for name in order:
        phase = result[name]
        per_run = "; ".join(
            f"{k}: {r['wall_s']:.0f} s, {r['env_steps']:,}, {r['test_success']}" for k, r in phase["runs"].items()
        )
        trained = "?" if phase["trained_s"] is None else f"{phase['trained_s']:.0f}"
        print(f"| {name} | {phase['wall_s']:.0f} | {trained} | {phase['load_before']:.2f} | {per_run} |")
    print(f"\nsweep speed-up: {result['speedup']}x; same test success per seed: {result['same_test_success']}")
    print(f"wrote {out / 'result.json'}")


if __name__ == "__main__":
    main()
