"""What a trial's run directory says about its run: stage, decisions, env steps, wall-clock.

Read-only and tolerant: a run directory is written by another process, so a file that is missing
or unreadable at this moment reads as "not yet" rather than an error.
"""

from __future__ import annotations

import csv
import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

STAGE_FILE, SUMMARY, METRICS = "stage.json", "summary.json", "metrics.csv"
TAIL_BYTES = 8192


@dataclass
class Progress:
    """A run's state as its files record it."""

    stage: str | None = None
    """The stage in progress (``done`` at the end); None before the run has recorded one."""
    decisions: int = 0
    """Manager decisions so far."""
    env_steps: int = 0
    """Env steps so far."""
    wall_s: float = 0.0
    """Seconds (s) the run has spent in its stages, over resumes."""

    @property
    def done(self) -> bool:
        return self.stage == "done"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def read_progress(run_dir: Path) -> Progress:
    """The `Progress` of `run_dir` (all zero before it exists)."""
    out = Progress()
    stage = _json(run_dir / STAGE_FILE)
    if isinstance(stage, dict):
        out.stage = stage.get("stage") if isinstance(stage.get("stage"), str) else None
        out.wall_s = round(sum(v for v in (stage.get("wall_s") or {}).values() if isinstance(v, int | float)), 2)
        for summary in (stage.get("finished") or {}).values():
            if isinstance(summary, dict) and isinstance(summary.get("env_steps"), int):
                out.env_steps = max(out.env_steps, summary["env_steps"])
    row = last_metrics_row(run_dir)
    if row is not None:
        out.decisions = _int(row.get("iteration"), out.decisions)
        out.env_steps = max(out.env_steps, _int(row.get("env_steps"), 0))
    summary = _json(run_dir / SUMMARY) if out.done else None
    if isinstance(summary, dict):
        out.decisions = _int(summary.get("iterations"), out.decisions)
        out.env_steps = _int(summary.get("env_steps"), out.env_steps)
        out.wall_s = float(summary.get("wall_s") or out.wall_s)
    return out


def read_summary(run_dir: Path) -> dict[str, Any] | None:
    """``summary.json`` of a finished run (None before the run is done)."""
    summary = _json(run_dir / SUMMARY)
    return summary if isinstance(summary, dict) else None


def last_metrics_row(run_dir: Path) -> dict[str, str] | None:
    """The last complete row of ``metrics.csv`` (its header and last ``TAIL_BYTES`` only)."""
    path = run_dir / METRICS
    try:
        with path.open("rb") as fh:
            header = fh.readline().decode()
            size = path.stat().st_size
            fh.seek(max(len(header), size - TAIL_BYTES))
            tail = fh.read().decode(errors="replace")
    except OSError:
        return None
    if not header.strip():
        return None
    lines = [line for line in tail.split("\n") if line.strip()]
    if not tail.endswith("\n"):
        lines = lines[:-1]  # the last line may still be being written
    if not lines:
        return None
    rows = list(csv.DictReader([header, lines[-1]]))
    return rows[0] if rows and None not in rows[0] else None


def _int(value: Any, default: int) -> int:
    try:
        return int(float(value))
    except (TypeError, ValueError):
        return default
