"""The record of a trial's launches (``SWEEP_DIR/attempts/<trial>.json``) and what its log says
about a failure; no Ray here."""

from __future__ import annotations

import json
import signal
import socket
import time
from pathlib import Path
from typing import Any

from flatland_tools.sweep.progress import Progress

ERROR_CHARS = 400


def now() -> str:
    return time.strftime("%Y-%m-%d %H:%M:%S")


class Attempts:
    """Every launch of a trial's process (and every start of the trial that found its run done and
    launched nothing, ``kind="skipped"``): new or resumed, the stage and decision it began and ended
    at, its exit code and error."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError):
            data = None
        self.records: list[dict[str, Any]] = data if isinstance(data, list) else []

    @property
    def count(self) -> int:
        """Launches of the process so far."""
        return sum(1 for r in self.records if r.get("kind") != "skipped")

    def start(self, args: list[str], progress: Progress, checkpoint_stage: str | None) -> dict[str, Any]:
        """Record a launch with ``flatland-train`` arguments `args` from `progress`."""
        record = {
            "attempt": self.count + 1,
            "kind": "resume" if progress.stage is not None else "new",
            "started": now(),
            "host": socket.gethostname(),
            "from_stage": progress.stage,
            "from_decisions": progress.decisions,
            "tune_checkpoint_stage": checkpoint_stage,
            "command": args,
        }
        self.records.append(record)
        self.write()
        return record

    def end(self, record: dict[str, Any], returncode: int | None, progress: Progress, error: str | None) -> None:
        record.update({"ended": now(), "returncode": returncode, "to_stage": progress.stage})
        record.update({"to_decisions": progress.decisions, "error": error})
        self.write()

    def note_skip(self, progress: Progress) -> None:
        self.records.append({"kind": "skipped", "started": now(), "from_stage": progress.stage})
        self.write()

    def last_error(self) -> str | None:
        return next((r["error"] for r in reversed(self.records) if r.get("error")), None)

    def write(self) -> None:
        from flatland_tools import runs

        runs.write_json(self.path, self.records)


def failure_text(returncode: int | None, log_path: Path) -> str:
    """One line: how the process ended, and the last ``error:`` line of this attempt's log (else,
    after a non-zero exit, its last line: e.g. a traceback's)."""
    if returncode is not None and returncode < 0:
        how = f"flatland-train was killed by {signal.Signals(-returncode).name}"
    elif returncode == 0:
        how = "flatland-train exited 0 but its run is not done"
    else:
        how = f"flatland-train exited with code {returncode}"
    lines = log_tail(log_path)
    errors = [line for line in lines if line.startswith("error:")]
    if errors:
        return f"{how}: {errors[-1]}"[:ERROR_CHARS]
    if returncode is not None and returncode > 0 and lines and not lines[-1].startswith("==="):
        return f"{how}: {lines[-1]}"[:ERROR_CHARS]
    return how


def log_tail(path: Path, size: int = 16384) -> list[str]:
    """The last lines of the last ``=== attempt`` section of `path` (progress-bar redraws split)."""
    try:
        with path.open("rb") as fh:
            fh.seek(max(0, path.stat().st_size - size))
            text = fh.read().decode(errors="replace")
    except OSError:
        return []
    text = text.rsplit("\n=== attempt", 1)[-1]
    return [" ".join(line.split()) for line in text.replace("\r", "\n").split("\n") if line.strip()]
