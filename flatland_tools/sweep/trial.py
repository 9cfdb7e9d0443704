"""The Ray Tune trainable of a sweep: one ``flatland-train`` process per trial.

The trial's run directory is its real checkpoint: a trial (re)started by Tune, after its process
died or on ``Tuner.restore``, runs ``flatland-train --resume`` when the run directory holds a
stage record, reports a finished run without running anything, and starts a new run otherwise.
Tune's own checkpoint is a small JSON (the stage) reported at every change of stage.

Every launch is recorded in ``SWEEP_DIR/attempts/<trial>.json``; the process's output goes to
``SWEEP_DIR/logs/<trial>.log``. The process runs in its own session (a Ctrl-C in the terminal
reaches the sweep's driver, not the trials) and is killed by the kernel when the worker that
started it dies (`flatland_tools.agents.processes.exit_with_parent`).
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

from flatland_tools.sweep.plan import TrialSpec, train_command
from flatland_tools.sweep.progress import Progress, read_progress

LOCK_WAIT_S = 120.0
"""How long (s) a trial waits for a previous, still living writer of its run directory to end."""
STOP_WAIT_S = 30.0
"""How long (s) a stopped trial's process may take to save after SIGTERM before it is killed."""


class TrialFailed(RuntimeError):
    """The trial's ``flatland-train`` process ended without finishing the run."""


def run_trial(config: dict[str, Any]) -> None:
    """Tune function trainable. `config`: ``trial`` (a `TrialSpec` dict), ``sweep_dir``, ``cwd``
    (where the process runs, if it exists on this node) and ``report_s`` (seconds between reports)."""
    from ray import tune

    trial = TrialSpec.from_dict(config["trial"])
    sweep_dir, run_dir = Path(config["sweep_dir"]), Path(trial.run_dir)
    attempts = Attempts(sweep_dir / "attempts" / f"{trial.name}.json")
    progress = read_progress(run_dir)
    if progress.done:
        attempts.note_skip(progress)
        tune.report(_metrics(progress, progress.wall_s, finished=True, attempt=attempts.count))
        return
    wait_for_lock(run_dir, LOCK_WAIT_S)
    resume = progress.stage is not None
    if not resume:
        discard_incomplete(run_dir, sweep_dir, trial.name, attempts.count + 1)
    checkpoint = tune.get_checkpoint()
    command = train_command(trial, resume, os.getpid())
    record = attempts.start(command, progress, _checkpoint_stage(checkpoint))
    cwd = config.get("cwd") if os.path.isdir(config.get("cwd") or "") else str(sweep_dir)
    log_path = sweep_dir / "logs" / f"{trial.name}.log"
    log_path.parent.mkdir(parents=True, exist_ok=True)
    with log_path.open("ab") as log:
        log.write(f"\n=== attempt {record['attempt']} ({'resume' if resume else 'new run'}) {_now()}\n".encode())
        log.flush()
        env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "PYTHONUNBUFFERED": "1"}
        proc = subprocess.Popen(
            command, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, cwd=cwd, env=env,
            start_new_session=True,
        )  # fmt: skip
        record["pid"] = proc.pid
        attempts.write()
        _stop_on_exit(proc)
        began = time.monotonic()
        _watch(proc, run_dir, float(config["report_s"]), progress, attempts.count)
    elapsed = progress.wall_s + time.monotonic() - began
    progress = read_progress(run_dir)
    error = None if progress.done and proc.returncode == 0 else failure_text(proc.returncode, log_path)
    attempts.end(record, proc.returncode, progress, error)
    if error is not None:
        raise TrialFailed(f"{trial.name}: {error}")
    tune.report(_metrics(progress, max(elapsed, progress.wall_s), finished=True, attempt=attempts.count))


def _watch(proc: subprocess.Popen, run_dir: Path, report_s: float, start: Progress, attempt: int) -> None:
    """Report the run's progress to Tune every `report_s` seconds (s) until `proc` ends; a
    checkpoint (the stage) goes with the first report of every stage."""
    from ray import tune

    began, last_report, stage = time.monotonic(), 0.0, None
    while proc.poll() is None:
        time.sleep(min(0.5, report_s))
        now = time.monotonic()
        if now - last_report < report_s:
            continue
        last_report = now
        progress = read_progress(run_dir)
        metrics = _metrics(progress, max(progress.wall_s, start.wall_s + now - began), finished=False, attempt=attempt)
        if progress.stage is not None and progress.stage != stage:
            stage = progress.stage
            with tempfile.TemporaryDirectory(prefix="flatland-sweep-ckpt-") as folder:
                (Path(folder) / "progress.json").write_text(_json_text(progress.to_dict()))
                tune.report(metrics, checkpoint=tune.Checkpoint.from_directory(folder))
        else:
            tune.report(metrics)


def _metrics(progress: Progress, elapsed_s: float, finished: bool, attempt: int) -> dict[str, Any]:
    return {
        "stage": progress.stage or "starting",
        "decisions": progress.decisions,
        "env_steps": progress.env_steps,
        "elapsed_s": round(elapsed_s, 1),
        "wall_s": progress.wall_s,
        "attempt": attempt,
        "finished": finished,
    }


def _checkpoint_stage(checkpoint: Any) -> str | None:
    """The stage that Tune's checkpoint of this trial recorded (None without one)."""
    if checkpoint is None:
        return None
    import json

    try:
        with checkpoint.as_directory() as folder:
            return json.loads((Path(folder) / "progress.json").read_text()).get("stage")
    except (OSError, ValueError, AttributeError):
        return None


def _json_text(data: Any) -> str:
    import json

    from flatland_tools import runs

    return json.dumps(runs.strict_json(data), allow_nan=False)


def _stop_on_exit(proc: subprocess.Popen) -> None:
    """When this worker exits in an orderly way, give `proc` SIGTERM (it saves, as after Ctrl-C) and
    `STOP_WAIT_S` to end; a worker that is killed takes `proc` with it (the kernel's death signal)."""
    import atexit

    def stop() -> None:
        if proc.poll() is not None:
            return
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(STOP_WAIT_S)
        except subprocess.TimeoutExpired:
            proc.kill()

    atexit.register(stop)


def wait_for_lock(run_dir: Path, timeout_s: float) -> None:
    """Return once no living process writes `run_dir` (a dead writer's lock is left for
    ``flatland-train`` to take over); `TrialFailed` after `timeout_s` seconds (s)."""
    from flatland_tools import runs

    if not (run_dir / runs.LOCK).exists():
        return
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            runs.RunLock(run_dir).acquire().release()
            return
        except runs.RunLockedError as exc:
            if time.monotonic() > deadline:
                raise TrialFailed(str(exc)) from None
            time.sleep(1.0)


def discard_incomplete(run_dir: Path, sweep_dir: Path, name: str, attempt: int) -> None:
    """Move a run directory that holds files but no stage record (its process died before the first
    save) to ``SWEEP_DIR/discarded/``: ``flatland-train`` can neither resume nor restart it, and it
    holds no progress to lose."""
    if not run_dir.is_dir() or not [p for p in run_dir.iterdir() if p.name != ".lock"]:
        return
    target = sweep_dir / "discarded" / f"{name}-attempt{attempt}-{int(time.time())}"
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.move(str(run_dir), str(target))


def failure_text(returncode: int | None, log_path: Path) -> str:
    """One line: how the process ended and the last ``error:`` line (else last line) of its log."""
    if returncode is not None and returncode < 0:
        how = f"flatland-train was killed by {signal.Signals(-returncode).name}"
    elif returncode == 0:
        how = "flatland-train exited 0 but its run is not done"
    else:
        how = f"flatland-train exited with code {returncode}"
    lines = _log_tail(log_path)
    errors = [line for line in lines if line.startswith("error:")]
    if errors:
        return f"{how}: {errors[-1]}"[:400]
    if returncode is not None and returncode > 0 and lines and not lines[-1].startswith("==="):
        return f"{how}: {lines[-1]}"[:400]  # e.g. the last line of a traceback
    return how


def _log_tail(path: Path, size: int = 16384) -> list[str]:
    """The last lines of this attempt in `path` (progress-bar redraws split into lines)."""
    try:
        with path.open("rb") as fh:
            fh.seek(max(0, path.stat().st_size - size))
            text = fh.read().decode(errors="replace")
    except OSError:
        return []
    text = text.rsplit("\n=== attempt", 1)[-1]
    return [" ".join(line.split()) for line in text.replace("\r", "\n").split("\n") if line.strip()]


def _now() -> str:
    return time.strftime("%Y-%m-%d %H:%M:%S")


class Attempts:
    """``SWEEP_DIR/attempts/<trial>.json``: every launch of the trial's process (or a finished run
    found and not run again): new or resumed, the stage it began and ended in, exit, error."""

    def __init__(self, path: Path) -> None:
        from flatland_tools import runs

        self.path = path
        data = runs.strict_json(_read(path))
        self.records: list[dict[str, Any]] = data if isinstance(data, list) else []

    @property
    def count(self) -> int:
        """Launches of the process so far."""
        return sum(1 for r in self.records if r.get("kind") != "skipped")

    def start(self, command: list[str], progress: Progress, checkpoint_stage: str | None) -> dict[str, Any]:
        record = {
            "attempt": self.count + 1,
            "kind": "resume" if progress.stage is not None else "new",
            "started": _now(),
            "host": socket.gethostname(),
            "from_stage": progress.stage,
            "tune_checkpoint_stage": checkpoint_stage,
            "from_decisions": progress.decisions,
            "command": command[4:],
        }
        self.records.append(record)
        self.write()
        return record

    def end(self, record: dict[str, Any], returncode: int | None, progress: Progress, error: str | None) -> None:
        record.update(
            {"ended": _now(), "returncode": returncode, "to_stage": progress.stage, "to_decisions": progress.decisions}
        )
        record["error"] = error
        self.write()

    def note_skip(self, progress: Progress) -> None:
        """A (re)started trial whose run is already done: nothing is run."""
        self.records.append({"kind": "skipped", "started": _now(), "from_stage": progress.stage})
        self.write()

    def write(self) -> None:
        from flatland_tools import runs

        runs.write_json(self.path, self.records)


def _read(path: Path) -> Any:
    import json

    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None
