"""Run directories: resolved config, atomic checkpoints, metrics (CSV + TensorBoard), summaries.

Layout of ``RUN_DIR``::

    config.json            the resolved HRLConfig
    checkpoints/last.pt    torch.save of a dict of tensors and primitives (weights_only-loadable)
    metrics.csv            one row per manager decision
    tensorboard/           the same metrics as TensorBoard scalars
    sequence.json          the manager's greedy macro-step sequence
    summary.json           totals at the end of training

Nothing is ever half-written: every file is written to a temporary sibling and renamed.
"""

from __future__ import annotations

import csv
import io
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import torch

CONFIG, CHECKPOINT, METRICS, SEQUENCE, SUMMARY = (
    "config.json",
    "checkpoints/last.pt",
    "metrics.csv",
    "sequence.json",
    "summary.json",
)
METRIC_FIELDS = (
    "iteration",
    "env_steps",
    "wall_s",
    "node",
    "macro_step",
    "depth",
    "worker_success",
    "worker_steps",
    "reward",
    "novel_states",
    "epsilon",
    "goal",
)


class RunDirError(RuntimeError):
    """A run directory is missing, incomplete or corrupt; the message says which file and why."""


def atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(path: Path, data: Any) -> None:
    atomic_write_bytes(path, (json.dumps(data, indent=2, sort_keys=True) + "\n").encode())


def read_json(path: Path) -> Any:
    if not path.is_file():
        raise RunDirError(f"{path} is missing")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise RunDirError(f"{path} is not valid JSON: {exc}") from exc


def save_checkpoint(run_dir: Path, state: dict[str, Any]) -> Path:
    """Atomically write ``checkpoints/last.pt``."""
    buffer = io.BytesIO()
    torch.save(state, buffer)
    path = run_dir / CHECKPOINT
    atomic_write_bytes(path, buffer.getvalue())
    return path


def load_checkpoint(run_dir: Path) -> dict[str, Any]:
    """Load ``checkpoints/last.pt`` with ``weights_only=True``; clear errors for missing/corrupt files."""
    path = run_dir / CHECKPOINT
    if not path.is_file():
        raise RunDirError(f"no checkpoint at {path}: is {run_dir} a flatland-train run directory?")
    try:
        state = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as exc:  # torch raises many types for truncated or foreign files
        raise RunDirError(f"checkpoint {path} is corrupt or not a flatland_tools checkpoint: {exc}") from exc
    if not isinstance(state, dict) or "format" not in state:
        raise RunDirError(f"checkpoint {path} is not a flatland_tools checkpoint")
    return state


class MetricsLog:
    """Appends metric rows to ``metrics.csv`` (flushed per row) and TensorBoard."""

    def __init__(self, run_dir: Path, tensorboard: bool = True) -> None:
        self.path = run_dir / METRICS
        new = not self.path.exists()
        self._fh = self.path.open("a", newline="")
        self._csv = csv.DictWriter(self._fh, fieldnames=METRIC_FIELDS, extrasaction="ignore")
        if new:
            self._csv.writeheader()
        self._tb = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self._tb = SummaryWriter(str(run_dir / "tensorboard"))

    def write(self, row: dict[str, Any]) -> None:
        self._csv.writerow(row)
        self._fh.flush()
        if self._tb is not None:
            step = int(row["iteration"])
            for key in ("worker_success", "worker_steps", "reward", "novel_states", "epsilon", "env_steps"):
                self._tb.add_scalar(f"manager/{key}", float(row[key]), step)
            self._tb.add_scalar(f"worker_success/{row['macro_step']}", float(row["worker_success"]), step)

    def truncate_after(self, iteration: int) -> None:
        """Drop rows past `iteration` (after a resume from an older checkpoint)."""
        self._fh.close()
        rows = read_metrics(self.path.parent)
        kept = [r for r in rows if int(r["iteration"]) <= iteration]
        out = io.StringIO()
        writer = csv.DictWriter(out, fieldnames=METRIC_FIELDS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(kept)
        atomic_write_bytes(self.path, out.getvalue().encode())
        self._fh = self.path.open("a", newline="")
        self._csv = csv.DictWriter(self._fh, fieldnames=METRIC_FIELDS, extrasaction="ignore")

    def close(self) -> None:
        self._fh.close()
        if self._tb is not None:
            self._tb.close()


def read_metrics(run_dir: Path) -> list[dict[str, str]]:
    path = run_dir / METRICS
    if not path.is_file():
        raise RunDirError(f"{path} is missing")
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))
