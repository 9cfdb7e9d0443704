"""``flatland-sweep``: bad input refused before anything exists; a smoke sweep on local Ray with one
table; a trial killed with SIGKILL retried from its run directory; an interrupted sweep resumed by
the same command without re-running finished trials; no trial process outliving the driver."""

from __future__ import annotations

import csv
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from flatland_tools import runs
from flatland_tools.agents.profiles import profile_config
from flatland_tools.cli import sweep_main
from flatland_tools.cli.sweep import sweep_parser
from flatland_tools.sweep.plan import parse_seeds, plan_sweep, write_plan
from flatland_tools.sweep.progress import last_metrics_row, read_progress

SWEEP = [sys.executable, "-c", "from flatland_tools.cli import sweep_main; sweep_main()"]
SMOKE = ["--profile", "smoke", "--inputs", "state", "--report-every", "1"]


def _sweep(out: Path, *flags: str) -> list[str]:
    return [*SWEEP, "--out", str(out), *SMOKE, *flags]


def _start(command: list[str], cwd: Path) -> subprocess.Popen:
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(command, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _finish(proc: subprocess.Popen, timeout: float = 400) -> tuple[int, str]:
    out, _ = proc.communicate(timeout=timeout)
    return proc.returncode, out


def _config(tmp_path: Path, **fields: object) -> Path:
    path = tmp_path / "fields.json"
    path.write_text(json.dumps(fields))
    return path


def _attempts(sweep: Path, trial: str) -> list[dict]:
    path = sweep / "attempts" / f"{trial}.json"
    return json.loads(path.read_text()) if path.is_file() else []


def _launches(sweep: Path, trial: str) -> list[dict]:
    return [r for r in _attempts(sweep, trial) if r["kind"] != "skipped"]


def _wait_for(condition, timeout: float, proc: subprocess.Popen | None = None, step: float = 0.1) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return
        if proc is not None and proc.poll() is not None:
            pytest.fail(f"the sweep ended (code {proc.returncode}) first:\n{proc.communicate()[0][-3000:]}")
        time.sleep(step)
    pytest.fail("timed out waiting")


def _decisions(run_dir: Path) -> int:
    row = last_metrics_row(run_dir)
    return int(row["iteration"]) if row else 0


def _lock_pid(run_dir: Path) -> int | None:
    try:
        return json.loads((run_dir / runs.LOCK).read_text())["pid"]
    except (OSError, ValueError, KeyError):
        return None


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(") ", 1)[-1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _descendants(pid: int) -> set[int]:
    """Every living process below `pid` (from /proc)."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(") ", 1)[-1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found, todo = set(), [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            if child not in found:
                found.add(child)
                todo.append(child)
    return {p for p in found if _alive(p)}


def _check_not_corrupt(run_dir: Path) -> None:
    """Every JSON strict and complete, every checkpoint loadable, metrics.csv one complete row per
    decision; a temporary file only beside the intact file it was to replace."""

    def not_strict(constant: str) -> None:
        raise ValueError(f"{constant} is not strict JSON")

    for path in run_dir.rglob("*.json"):
        json.loads(path.read_text(), parse_constant=not_strict)
    for path in run_dir.rglob("*.pt"):
        assert isinstance(torch.load(path, weights_only=True, map_location="cpu"), dict), path
    with (run_dir / runs.METRICS).open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["iteration"]) for r in rows] == list(range(1, len(rows) + 1))
    assert all(None not in r and all(v is not None for v in r.values()) for r in rows)
    for tmp in run_dir.rglob("*.tmp"):  # only a killed writer's half-written sibling of an intact file
        match = re.fullmatch(r"\.(.+)\.[^.]+\.tmp", tmp.name)
        assert match and (tmp.parent / match.group(1)).is_file(), tmp
        print(f"left by the killed process (the file it replaces is intact): {tmp.relative_to(run_dir)}")


# -- bad input ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("flags", "expected"),
    [
        (["--seeds", "3-1"], "range 3-1 is empty"),
        (["--seeds", "0,x"], "expected seeds"),
        (["--seeds", "0,0"], "more than once"),
        (["--seeds", "0-1", "--grid", "pipeline.polish_rounds=20,40", "--grid", "pipeline.no_such=1,2"], "no_such"),
        (["--seeds", "0", "--grid", "ppo.learning_rate=1e-3,fast"], "ppo.learning_rate"),
        (["--seeds", "0", "--grid", "pipeline.polish_rounds"], "expected KEY=V1,V2"),
        (["--seeds", "0", "--grid", "seed=1,2"], "--seeds"),
        (["--seeds", "0", "--grid", "inputs=vision,state", "--inputs", "state"], "--inputs"),
        (["--seeds", "0", "--cpus-per-trial", "0"], "--cpus-per-trial"),
        (["--seeds", "0", "--address", "127.0.0.1:1"], "no Ray cluster answers"),
    ],
)
def test_bad_input_exits_2_with_one_error_line_and_creates_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture, flags: list[str], expected: str
) -> None:
    out = tmp_path / "sweep"
    with pytest.raises(SystemExit) as exc:
        sweep_main([*flags, "--profile", "smoke", "--out", str(out)])
    err = capsys.readouterr().err
    assert exc.value.code == 2, err
    assert err.count("\n") == 1 and err.startswith("error: ") and expected in err, err
    assert not out.exists()


def test_a_config_file_that_does_not_parse_or_an_out_in_a_run_dir_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{polish_rounds: 3")
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "stage.json").write_text('{"stage": "discover"}')
    before = sorted(p.name for p in tmp_path.iterdir())
    for flags, expected in (
        (["--config", str(bad), "--out", str(tmp_path / "sweep")], "not valid JSON"),
        (["--out", str(run_dir / "sweep")], "inside the run directory"),
    ):
        with pytest.raises(SystemExit) as exc:
            sweep_main(["--seeds", "0-1", "--profile", "smoke", *flags])
        err = capsys.readouterr().err
        assert exc.value.code == 2 and err.startswith("error: ") and expected in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert sorted(p.name for p in run_dir.iterdir()) == ["stage.json"]


def test_a_sweep_folder_of_another_sweep_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "sweep"
    write_plan(plan_sweep(sweep_parser().parse_args(["--seeds", "0-1", "--profile", "smoke", "--out", str(out)])))
    before = sorted(str(p) for p in out.rglob("*"))
    with pytest.raises(SystemExit) as exc:
        sweep_main(["--seeds", "0-2", "--profile", "smoke", "--out", str(out)])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "holds another sweep" in err and "s2" in err, err
    assert sorted(str(p) for p in out.rglob("*")) == before


def test_seed_ranges_and_lists() -> None:
    assert parse_seeds("0-4") == [0, 1, 2, 3, 4]
    assert parse_seeds("0-2,9") == [0, 1, 2, 9]
    assert parse_seeds("7") == [7]


GRID = ["--grid", "pipeline.polish_rounds=20,40", "--grid", "ppo.learning_rate=1e-3,3e-4"]


def test_dotted_grid_keys_map_onto_the_config_nesting(tmp_path: Path) -> None:
    args = sweep_parser().parse_args(["--seeds", "0-1", "--profile", "smoke", "--out", str(tmp_path / "s"), *GRID])
    plan = plan_sweep(args)
    assert [s.label for s in plan.settings] == [
        "polish_rounds=20,learning_rate=1e-3",
        "polish_rounds=20,learning_rate=3e-4",
        "polish_rounds=40,learning_rate=1e-3",
        "polish_rounds=40,learning_rate=3e-4",
    ]
    assert len(plan.trials) == 8 and plan.trials[1].name == "polish_rounds=20,learning_rate=1e-3-s1"
    fields = plan.setting_fields["polish_rounds=40,learning_rate=3e-4"]
    assert fields == {"pipeline": {"polish_rounds": 40}, "ppo": {"learning_rate": 3e-4}}
    config = profile_config("smoke", **fields)
    assert config.pipeline.polish_rounds == 40 and config.ppo.learning_rate == 3e-4
    assert not (tmp_path / "s").exists()


# -- on local Ray -----------------------------------------------------------------------------------


def test_a_smoke_sweep_runs_two_trials_and_writes_one_table(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    start = time.monotonic()
    code, log = _finish(_start(_sweep(out, "--seeds", "0-1"), tmp_path))
    assert code == 0, log[-4000:]
    print(f"smoke sweep of 2 trials: {time.monotonic() - start:.1f} s")  # under 2 minutes on an idle 2-core machine
    table = json.loads((out / "table.json").read_text())
    assert sorted(table["trials"]) == ["s0", "s1"]
    for name, trial in table["trials"].items():
        run_dir = out / "trials" / name
        summary = json.loads((run_dir / "summary.json").read_text())
        assert read_progress(run_dir).done and trial["status"] == "done" and trial["error"] is None
        assert trial["wall_s"] == summary["wall_s"] and trial["env_steps"] == summary["env_steps"]
        assert trial["eval"]["episodes"] == 3 and trial["attempts"] == 1
        assert list((out / "tensorboard" / name).resolve().glob("events.out.tfevents.*"))
    setting = table["settings"]["default"]
    assert setting["runs"] == 2 and setting["run_names"] == ["s0", "s1"] and setting["failed"] == 0
    success = [table["trials"][n]["eval"]["overall_success"] for n in ("s0", "s1")]
    assert setting["overall_success"] == pytest.approx(sum(success) / 2)
    markdown = (out / "table.md").read_text()
    assert "| sub-task | s0 | s1 | default (2 seeds) |" in markdown
    assert "**wall-clock (min)**" in markdown and "**env steps**" in markdown
    assert markdown in log  # printed too
    assert re.search(r"s0\s+running\s+stage discover\s+decisions\s+\d+\s+env steps", log)  # the live view
    assert re.search(r"s1\s+done\s+stage done", log)
    assert (out / "eval" / "tables.json").is_file()  # flatland-eval's own output

    def strict(constant: str) -> float:
        raise ValueError(f"not strict JSON: {constant}")

    written = [p for p in out.rglob("*.json") if "ray" not in p.relative_to(out).parts]  # Ray Tune's own aside
    assert len(written) >= 10
    for path in written:
        json.loads(path.read_text(), parse_constant=strict)


@pytest.mark.slow
def test_a_trial_killed_with_sigkill_is_resumed_from_its_checkpoint(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    fields = _config(tmp_path, iterations=8, pipeline={"stop_at_way_home": False})
    proc = _start(_sweep(out, "--seeds", "0-1", "--config", str(fields)), tmp_path)
    victim = out / "trials" / "s0"
    _wait_for(lambda: _decisions(victim) >= 2 and _lock_pid(victim) is not None, 200, proc, step=0.05)
    pid = _lock_pid(victim)
    os.kill(pid, signal.SIGKILL)
    code, log = _finish(proc)
    assert code == 0, log[-4000:]
    first, second = _launches(out, "s0")
    assert first["returncode"] == -signal.SIGKILL and first["error"] == "flatland-train was killed by SIGKILL"
    assert first["pid"] == pid and first["to_stage"] == "discover" and first["to_decisions"] >= 2
    assert second["kind"] == "resume" and second["command"][:3] == ["--resume", "--out", str(victim)]
    assert second["from_stage"] == "discover" and second["from_decisions"] >= 2 and second["returncode"] == 0
    assert second["tune_checkpoint_stage"] == "discover"
    assert [r["kind"] for r in _launches(out, "s1")] == ["new"]
    stages = json.loads((victim / "stage.json").read_text())
    assert stages["stage"] == "done" and stages["finished"]["discover"]["decisions"] == 8
    for run_dir in (out / "trials").iterdir():
        _check_not_corrupt(run_dir)
    table = json.loads((out / "table.json").read_text())
    assert table["trials"]["s0"]["status"] == "done" and table["trials"]["s0"]["attempts"] == 2
    print("stage log of the killed trial s0:", json.dumps(stages, indent=1))
    print("its attempts:", json.dumps(_attempts(out, "s0"), indent=1))
    print("the sweep's output:", log)


@pytest.mark.slow
def test_a_trial_that_keeps_failing_is_reported_failed_and_the_others_finish(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    # a valid config field whose value flatland-train refuses when the run starts (exit 2)
    grid = ["--grid", 'pipeline.teacher_from="",/no/such/run']
    code, log = _finish(_start(_sweep(out, "--seeds", "0", "--max-failures", "1", *grid), tmp_path))
    assert code == 1, log[-4000:]
    table = json.loads((out / "table.json").read_text())
    good, bad = "teacher_from=__-s0", "teacher_from=_no_such_run-s0"
    assert {n: t["status"] for n, t in table["trials"].items()} == {good: "done", bad: "failed"}
    failed = table["trials"][bad]
    assert "exited with code 2" in failed["error"] and "/no/such/run is not a flatland-train run" in failed["error"]
    assert failed["attempts"] == 2  # the first launch and one retry (--max-failures 1)
    setting = table["settings"]["teacher_from=_no_such_run"]
    assert setting["overall_success"] == 0.0 and setting["failed"] == 1 and setting["runs"] == 1
    assert f"failed: {failed['error']}"[:150] in (out / "table.md").read_text()


def test_a_failed_trial_enters_its_settings_mean_as_zero_success() -> None:
    from flatland_tools.report.tables import aggregate
    from flatland_tools.sweep.table import failed_row

    done = {"sequence": ["a"], "episodes": 4, "overall_success": 0.5, "greedy_overall_success": 0.25}
    done |= {"subtask_success": [1.0], "subtask_steps_mean": [10.0], "overall_steps_mean": 40.0}
    row = aggregate(["s0", "s1"], [done, failed_row([done], 4)])
    assert row["overall_success"] == 0.25 and row["overall_success_n"] == 2
    assert row["greedy_overall_success"] == 0.125
    assert row["subtask_success"] == [1.0] and row["subtask_success_n"] == [1]  # missing, not zero
    assert row["overall_steps_mean"] == 40.0 and row["overall_steps_n"] == 1


@pytest.mark.slow
def test_an_interrupted_sweep_resumes_without_rerunning_finished_trials(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    fields = _config(tmp_path, pipeline={"stop_at_way_home": False})
    command = _sweep(out, "--seeds", "0", "--grid", "iterations=2,20", "--config", str(fields))
    proc = _start(command, tmp_path)
    short, long = out / "trials" / "iterations=2-s0", out / "trials" / "iterations=20-s0"
    _wait_for(lambda: read_progress(short).done and _decisions(long) >= 2, 200, proc)
    proc.send_signal(signal.SIGINT)
    code, first_log = _finish(proc, timeout=120)
    assert code == 130 and "re-run the same command to resume" in first_log, first_log[-4000:]
    assert not read_progress(long).done
    code, log = _finish(_start(command, tmp_path))
    assert code == 0, log[-4000:]
    ran_again = {n: len(_launches(out, n)) for n in ("iterations=2-s0", "iterations=20-s0")}
    assert ran_again == {"iterations=2-s0": 1, "iterations=20-s0": 2}
    # a finished trial that Tune had recorded as finished is not even started again; one finished
    # just before the interrupt may be started, finds its run done and launches nothing ("skipped")
    assert all(r["kind"] == "skipped" for r in _attempts(out, "iterations=2-s0")[1:])
    resumed = _launches(out, "iterations=20-s0")[1]
    assert resumed["kind"] == "resume" and resumed["from_decisions"] >= 2
    assert read_progress(long).done and read_progress(long).decisions == 20
    print("the interrupted sweep's output:", first_log, "\nthe same command again:", log)
    print("launches per trial:", ran_again, "\nattempts:", json.dumps(_attempts(out, "iterations=20-s0"), indent=1))


RAY_SERVICES = ("gcs_server", "raylet", "ray::DashboardAgent", "ray::RuntimeEnvAgent", "log_monitor", "dashboard")
"""Ray's own node processes (a local Ray's, started by the driver): everything else below the
driver is a trial's (Ray's worker processes, flatland-train and its children)."""


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
    except OSError:
        return ""


def _gone_within(pids: set[int], timeout: float) -> dict[int, str]:
    """The processes of `pids` still alive after `timeout` seconds (s), with their command lines."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.5)
    return {p: _cmdline(p)[:100] for p in pids if _alive(p)}


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL], ids=lambda s: s.name)
def test_no_trial_process_outlives_the_driver(tmp_path: Path, signum: signal.Signals) -> None:
    out = tmp_path / "sweep"
    fields = _config(tmp_path, iterations=200, pipeline={"stop_at_way_home": False, "budget_steps": 10**9})
    proc = _start(_sweep(out, "--seeds", "0-1", "--config", str(fields)), tmp_path)
    run_dirs = [out / "trials" / "s0", out / "trials" / "s1"]
    _wait_for(lambda: all(_decisions(d) >= 1 for d in run_dirs), 200, proc)
    tree = {p: _cmdline(p) for p in _descendants(proc.pid)}
    trial_processes = {p for p, cmd in tree.items() if not any(s in cmd for s in RAY_SERVICES)}
    assert {_lock_pid(d) for d in run_dirs} <= trial_processes, tree
    proc.send_signal(signum)
    code, log = _finish(proc, timeout=120)
    assert code == (-signal.SIGKILL if signum == signal.SIGKILL else 130), log[-4000:]
    ended = time.monotonic()
    assert not _gone_within(trial_processes, 30), "trial processes outlived the driver"
    trials_s = time.monotonic() - ended
    # Ray's own agents notice their raylet's death and exit by themselves (after about a minute
    # when the driver was killed and could not shut Ray down)
    assert not _gone_within(set(tree), 150 if signum == signal.SIGKILL else 30)
    print(
        f"{signum.name}: trial processes gone {trials_s:.1f} s, all {time.monotonic() - ended:.1f} s after the driver"
    )
