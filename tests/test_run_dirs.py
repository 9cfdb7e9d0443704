"""Run directories: one writer at a time (a lock a dead owner does not keep), the run's own copy of
its scene, no orphaned child processes, strict JSON with the user's umask, and every config field
(seed, backend, inputs and scene included) settable through --config and checked before anything
is written."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flatland_tools import runs
from flatland_tools.cli import eval_main, train_main

TRAIN = [sys.executable, "-c", "from flatland_tools.cli import train_main; train_main()"]
ENV = {**os.environ, "SDL_VIDEODRIVER": "dummy"}


def _fails(argv: list[str], capsys: pytest.CaptureFixture, *expected: str) -> str:
    with pytest.raises(SystemExit) as exc:
        train_main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2, err
    assert err.startswith("error: ") and err.count("\n") == 1, err  # one line, no traceback
    for text in expected:
        assert text in err, err
    return err


def _wait_for(condition, timeout: float = 300.0) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if condition():
            return
        time.sleep(0.05)
    raise AssertionError("timed out")


def _children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    stat = Path(f"/proc/{pid}/stat")
    return not stat.exists() or stat.read_text().split(") ")[-1].split()[0] != "Z"


def test_a_second_trainer_on_the_same_run_is_refused_and_a_dead_owners_lock_is_taken_over(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    out = tmp_path / "run"
    config = tmp_path / "long.json"
    config.write_text(json.dumps({"iterations": 50, "pipeline": {"budget_steps": 10**9}}))
    first = subprocess.Popen(
        [*TRAIN, "--profile", "smoke", "--inputs", "state", "--config", str(config), "--out", str(out)], env=ENV
    )
    try:
        _wait_for(lambda: (out / runs.METRICS).is_file() and len(runs.read_metrics(out)) >= 1)
        lock = json.loads((out / runs.LOCK).read_text())
        assert lock["pid"] == first.pid
        _fails(["--profile", "smoke", "--inputs", "state", "--out", str(out)], capsys, "already holds a run")
        _fails(["--resume", "--out", str(out)], capsys, f"is being written by pid {first.pid}")
        first.send_signal(signal.SIGKILL)
        first.wait()
    finally:
        first.kill()
    assert (out / runs.LOCK).is_file()  # kill -9 leaves the lock behind
    short = tmp_path / "short.json"
    short.write_text(json.dumps({"iterations": 2}))
    train_main(["--resume", "--out", str(out), "--config", str(short)])  # ... and a resume takes it over
    assert not (out / runs.LOCK).exists()
    assert json.loads((out / runs.SUMMARY).read_text())["test_success"] is not None


DISTIL_TWO = """
from flatland_tools.agents.hierarchy import distill

def two_workers(teacher):  # a teacher whose sequence runs two learned workers
    return [(w.macro, teacher.root) for w in list(teacher.workers.values())[:2]]

distill.sequence_nodes = two_workers
from flatland_tools.cli import train_main
train_main()
"""


def test_sigterm_to_a_distilling_trainer_leaves_no_child_alive(tmp_path: Path) -> None:
    out = tmp_path / "run"
    config = tmp_path / "distil.json"
    # long DAgger rounds in two processes give time to send the signal
    config.write_text(
        json.dumps({"iterations": 4, "pipeline": {"distill_processes": 2, "distill_rounds": 50, "distill_steps": 512}})
    )
    argv = ["--profile", "smoke", "--inputs", "vision", "--config", str(config), "--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-c", DISTIL_TWO, *argv], env=ENV)
    try:
        _wait_for(lambda: len(_children(proc.pid)) >= 3, timeout=240)  # two workers + the resource tracker
        children = _children(proc.pid)
        time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
    finally:
        proc.kill()
    time.sleep(3.0)
    assert proc.returncode == 130
    assert not [c for c in children if _alive(c)]
    assert json.loads((out / "stage.json").read_text())["stage"] == "distill"  # saved: --resume goes on


def test_the_run_simulates_its_own_copy_of_the_scene(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from flatland_tools.spec import paper_t_tool, save

    scene = tmp_path / "scene.json"
    save(paper_t_tool(), scene)
    out = tmp_path / "run"
    two = tmp_path / "two.json"
    two.write_text(json.dumps({"iterations": 2, "scene": str(scene), "seed": 5, "inputs": "state"}))
    train_main(["--profile", "smoke", "--config", str(two), "--out", str(out)])
    config = json.loads((out / runs.CONFIG).read_text())
    assert config["seed"] == 5 and config["inputs"] == "state" and config["scene"] == str(scene)  # set by --config
    assert (out / runs.SCENE).read_text() == scene.read_text() and len(config["scene_sha256"]) == 64
    data = json.loads(scene.read_text())
    data["target"]["mass"] = data["target"]["mass"] * 2
    scene.write_text(json.dumps(data))  # the user edits the file the run started from
    capsys.readouterr()
    train_main(["--resume", "--out", str(out)])
    assert "changed" in capsys.readouterr().err
    eval_main([str(out), "--episodes", "1", "--no-baselines", "--out", str(tmp_path / "eval")])
    assert f"using the run's copy {(out / runs.SCENE).resolve()}" in capsys.readouterr().err


def test_every_json_a_run_and_its_evaluation_write_is_strict_and_files_follow_the_umask(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        out = tmp_path / "run"
        two = tmp_path / "two.json"
        two.write_text(json.dumps({"iterations": 2}))
        train_main(["--profile", "smoke", "--inputs", "state", "--config", str(two), "--out", str(out)])
        eval_main([str(out), "--episodes", "2", "--out", str(tmp_path / "eval")])
    finally:
        os.umask(old)

    def strict(constant: str) -> float:
        raise ValueError(f"not strict JSON: {constant}")

    written = [*out.rglob("*.json"), *(tmp_path / "eval").rglob("*.json")]
    assert len(written) >= 6
    for path in written:
        json.loads(path.read_text(), parse_constant=strict)
        assert path.stat().st_mode & 0o777 == 0o644, path


@pytest.mark.parametrize(
    ("fields", "expected"),
    [
        ({"iterations": "abc"}, "'iterations' must be an integer"),
        ({"iterations": -1}, "'iterations' must be at least 0"),
        ({"worker_steps": -5}, "'worker_steps' must be at least 1"),
        ({"ppo": {"learning_rate": float("nan")}}, "'ppo.learning_rate' must be a positive finite number"),
        ({"mask_macro_steps": 1}, "'mask_macro_steps' must be true or false"),
        ({"seed": True}, "'seed' must be an integer"),
        ({"backend": "mujoco"}, "'backend' must be one of"),
        ({"inputs": "pixels"}, "'inputs' must be one of"),
        ({"scene": "nowhere"}, "unknown scene 'nowhere'"),
        ({"pipeline": {"validate_every": 0}}, "'pipeline.validate_every' must be at least 1"),
        ({"pipeline": {"target_success": 2}}, "'pipeline.target_success' must be between 0 and 1"),
        ({"pipeline": 3}, "'pipeline' must be an object"),
        ({"pipline": {}}, "unknown config field(s) ['pipline']"),
    ],
)
def test_a_bad_config_fails_in_one_line_naming_the_field_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture, fields: dict, expected: str
) -> None:
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(fields))
    _fails(["--profile", "smoke", "--config", str(path), "--out", str(tmp_path / "run")], capsys, expected)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        (b"\xff\xfe{\x00}\x00", "is not UTF-8"),
        (b"[" * 100_000 + b"]" * 100_000, "not valid JSON"),
        (b'{"seed": ' + b"9" * 5000 + b"}", "not valid JSON"),
        (b"[1, 2]", "must hold a JSON object"),
        (b"{" + b" " * 2_000_000 + b"}", "larger than"),
    ],
)
def test_a_config_file_a_loader_would_choke_on_fails_cleanly(
    tmp_path: Path, capsys: pytest.CaptureFixture, content: bytes, expected: str
) -> None:
    path = tmp_path / "bad.json"
    path.write_bytes(content)
    err = _fails(["--profile", "smoke", "--config", str(path), "--out", str(tmp_path / "run")], capsys, expected)
    assert str(path) in err and len(err) < 600
    assert not (tmp_path / "run").exists()


def test_bad_flags_fail_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = ["--out", str(tmp_path / "run")]
    _fails(["--seed", "-1", *out], capsys, "--seed must be 0 or more")
    _fails(["--scene", "nowhere", *out], capsys, "unknown scene")
    _fails(["--resume", *out], capsys, "holds no pipeline run")
    with pytest.raises(SystemExit):
        train_main(["--budget", "-3", *out])
    assert "must be between 1 and 1e12 env steps" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


# -- damaged run directories: resume and eval fail in one line (or repair a log, with a warning) ------

DAMAGED: dict[str, tuple[str, bytes, str | None]] = {
    # name: (file, new content, expected error text; None: the resume goes on, with a warning)
    "config_binary": (runs.CONFIG, b"\x00\xff\x01", "is not UTF-8"),
    "config_truncated": (runs.CONFIG, b'{"seed": ', "is not valid JSON"),
    "config_array": (runs.CONFIG, b"[1, 2]", "does not hold a JSON object"),
    "config_unknown_field": (runs.CONFIG, b'{"sede": 3}', "unknown config field(s) ['sede']"),
    "config_bad_value": (runs.CONFIG, b'{"pool_size": -4}', "'pool_size' must be at least 1"),
    "config_nan": (runs.CONFIG, b'{"goal_reward": NaN}', "'goal_reward' must be a non-negative finite number"),
    "config_huge_int": (runs.CONFIG, b'{"seed": ' + b"7" * 5000 + b"}", "is not valid JSON"),
    "stage_garbage": ("stage.json", b"garbage", "is not valid JSON"),
    "stage_unknown": ("stage.json", b'{"stage": "polishing"}', "does not name a stage"),
    "stage_bad_types": ("stage.json", b'{"stage": "polish", "phase": 3}', "must be objects"),
    "stage_deep": ("stage.json", b"[" * 50_000 + b"]" * 50_000, "is not valid JSON"),
    "checkpoint_garbage": (runs.CHECKPOINT, b"not a checkpoint", "corrupt"),
    "checkpoint_empty": (runs.CHECKPOINT, b"", "corrupt"),
    "metrics_binary": (runs.METRICS, b"\xff\xfe\x00garbage", None),
    "metrics_bad_rows": (runs.METRICS, b"iteration,env_steps\nabc,1\n1,2\n", None),
    "lock_garbage": (runs.LOCK, b"\x00not json", None),  # an unreadable lock is a stale one
}


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("damage")
    (root / "two.json").write_text(json.dumps({"iterations": 2}))
    train_main(
        ["--profile", "smoke", "--inputs", "state", "--config", str(root / "two.json"), "--out", str(root / "run")]
    )
    return root / "run"


@pytest.mark.parametrize("case", sorted(DAMAGED))
def test_a_damaged_run_directory_is_refused_in_one_line_or_repaired(
    case: str, finished_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    import shutil

    run = Path(shutil.copytree(finished_run, tmp_path / "run"))
    name, content, expected = DAMAGED[case]
    if case in ("config_unknown_field", "config_bad_value", "config_nan"):  # one bad field in a real config
        content = json.dumps({**json.loads((finished_run / runs.CONFIG).read_text()), **json.loads(content)}).encode()
    (run / name).write_bytes(content)
    if expected is None:
        train_main(["--resume", "--out", str(run)])
        assert json.loads((run / "stage.json").read_text())["stage"] == "done"
        return
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    err = _fails(["--resume", "--out", str(run)], capsys, expected)
    assert len(err) < 600
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before  # nothing written
    if case in ("config_binary", "config_truncated", "config_array", "checkpoint_garbage", "checkpoint_empty"):
        # (eval simulates what the checkpoint holds: a config.json that parses is only checked against it)
        with pytest.raises(SystemExit) as exc:
            eval_main([str(run), "--episodes", "1", "--no-baselines", "--out", str(tmp_path / "eval")])
        assert exc.value.code == 2 and capsys.readouterr().err.startswith("error: ")
