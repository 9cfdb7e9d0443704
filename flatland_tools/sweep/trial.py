"""The Ray Tune trainable of a sweep: one ``flatland-train`` process per trial.

The trial's run directory is its real checkpoint: a trial (re)started by Tune, after its process
died or on ``Tuner.restore``, runs ``flatland-train --resume`` when the run directory holds a stage
record, reports a finished run without running anything, and starts a new run otherwise. Tune's
own checkpoint is the run's progress (stage, decisions), saved at every change of stage.

Every launch is recorded in ``SWEEP_DIR/attempts/<trial>.json`` (`Attempts`); the process's output
goes to ``SWEEP_DIR/logs/<trial>.log``. The process runs in its own session (a Ctrl-C in the
terminal reaches the driver, not the trials); a trial that Tune stops (the sweep was interrupted)
gives it SIGTERM, so that it saves as after Ctrl-C; and the kernel kills it when the Ray worker
that started it dies (`flatland_tools.agents.processes.exit_with_parent`).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

from ray import tune
from ray.tune.result import DONE, SHOULD_CHECKPOINT

from flatland_tools.sweep.attempts import Attempts, failure_text, now
from flatland_tools.sweep.plan import TrialSpec, train_command
from flatland_tools.sweep.progress import Progress, read_progress, read_summary

LOCK_WAIT_S = 120.0
"""How long (s) a trial waits for a previous, still living writer of its run directory to end."""
STOP_WAIT_S = 60.0
"""How long (s) a stopped trial's process may take to save after SIGTERM before it is killed."""


class TrialFailed(RuntimeError):
    """The trial's ``flatland-train`` process ended without finishing the run."""


class FlatlandTrial(tune.Trainable):
    """One trial. Config: ``trial`` (a `TrialSpec` dict), ``sweep_dir``, ``cwd`` (where the process
    runs, if it exists on this node) and ``report_s`` (seconds between Tune results)."""

    def setup(self, config: dict[str, Any]) -> None:
        self.spec = TrialSpec.from_dict(config["trial"])
        self.sweep_dir, self.run_dir = Path(config["sweep_dir"]), Path(self.spec.run_dir)
        self.report_s = float(config["report_s"])
        self.cwd = config["cwd"] if os.path.isdir(config.get("cwd") or "") else str(self.sweep_dir)
        self.log_path = self.sweep_dir / "logs" / f"{self.spec.name}.log"
        self.attempts = Attempts(self.sweep_dir / "attempts" / f"{self.spec.name}.json")
        self.proc: subprocess.Popen | None = None
        self.record: dict[str, Any] = {}
        self.start = Progress()
        self.began = 0.0
        self.stage: str | None = None
        self.tune_stage: str | None = None

    def load_checkpoint(self, checkpoint: dict[str, Any] | None) -> None:
        self.tune_stage = (checkpoint or {}).get("stage")

    def save_checkpoint(self, checkpoint_dir: str) -> dict[str, Any]:
        return read_progress(self.run_dir).to_dict()

    def step(self) -> dict[str, Any]:
        if self.proc is None:
            finished = self._begin()
            if finished is not None:
                return finished
        deadline = time.monotonic() + self.report_s
        while self.proc.poll() is None and time.monotonic() < deadline:
            time.sleep(min(0.5, self.report_s))
        if self.proc.poll() is not None:
            return self._end()
        progress = read_progress(self.run_dir)
        result = self._metrics(progress, finished=False)
        if progress.stage is not None and progress.stage != self.stage:
            self.stage, result[SHOULD_CHECKPOINT] = progress.stage, True
        return result

    def cleanup(self) -> None:
        """A trial stopped while its process runs (the sweep was interrupted): SIGTERM, so that the
        run saves and exits as after Ctrl-C; killed after `STOP_WAIT_S`."""
        if self.proc is None or self.proc.poll() is not None:
            return
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(STOP_WAIT_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        progress = read_progress(self.run_dir)
        self.attempts.end(self.record, self.proc.returncode, progress, "stopped: the sweep was interrupted")

    # the process

    def _begin(self) -> dict[str, Any] | None:
        """Launch the trial's process; or, if its run is done already, the final result."""
        progress = read_progress(self.run_dir)
        if progress.done and read_summary(self.run_dir) is not None:
            self.attempts.note_skip(progress)
            return {**self._metrics(progress, finished=True), DONE: True}
        wait_for_lock(self.run_dir, LOCK_WAIT_S)
        resume = progress.stage is not None  # also a done run whose summary was not written yet
        if not resume:
            discard_incomplete(self.run_dir, self.sweep_dir, self.spec.name, self.attempts.count + 1)
        command = train_command(self.spec, resume, os.getpid())
        self.record = self.attempts.start(command[4:], progress, self.tune_stage)
        self.start, self.began, self.stage = progress, time.monotonic(), progress.stage
        title = f"attempt {self.record['attempt']} ({'resume' if resume else 'new run'})"
        self.proc = launch(command, self.cwd, self.log_path, title)
        self.record["pid"] = self.proc.pid
        self.attempts.write()
        return None

    def _end(self) -> dict[str, Any]:
        """The final result of a process that exited; `TrialFailed` unless its run is done."""
        progress = read_progress(self.run_dir)
        code = self.proc.returncode
        finished = progress.done and read_summary(self.run_dir) is not None and code == 0
        error = None if finished else failure_text(code, self.log_path)
        self.attempts.end(self.record, code, progress, error)
        if error is not None:
            raise TrialFailed(f"{self.spec.name}: {error}")
        return {**self._metrics(progress, finished=True), DONE: True}

    def _metrics(self, progress: Progress, finished: bool) -> dict[str, Any]:
        elapsed = progress.wall_s if self.proc is None else self.start.wall_s + time.monotonic() - self.began
        return {
            "stage": progress.stage or "starting",
            "decisions": progress.decisions,
            "env_steps": progress.env_steps,
            "elapsed_s": round(max(elapsed, progress.wall_s), 1),
            "wall_s": progress.wall_s,
            "attempt": self.attempts.count,
            "finished": finished,
        }


def launch(command: list[str], cwd: str, log_path: Path, title: str) -> subprocess.Popen:
    """Start `command` in its own session, its output appended to `log_path` under a ``=== title``
    line."""
    log_path.parent.mkdir(parents=True, exist_ok=True)
    with log_path.open("ab") as log:
        log.write(f"\n=== {title} {now()}\n".encode())
        log.flush()
        env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "PYTHONUNBUFFERED": "1"}
        return subprocess.Popen(
            command, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, cwd=cwd, env=env,
            start_new_session=True,
        )  # fmt: skip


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
    """Move a run directory that holds files but no stage record (its process died before its first
    save) to ``SWEEP_DIR/discarded/``: ``flatland-train`` can neither resume nor restart it, and it
    holds no progress to lose."""
    if not run_dir.is_dir() or not [p for p in run_dir.iterdir() if p.name != ".lock"]:
        return
    target = sweep_dir / "discarded" / f"{name}-attempt{attempt}-{int(time.time())}"
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.move(str(run_dir), str(target))
