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
import hashlib
import io
import json
import math
import os
import socket
import sys
import tempfile
import time
from collections.abc import Callable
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
    "td_loss",
    "q_chosen",
    "q_max",
)
WORKER_SCALARS = {
    "pg_loss": "losses/policy_loss",
    "v_loss": "losses/value_loss",
    "entropy": "losses/entropy",
    "approx_kl": "losses/approx_kl",
    "clipfrac": "losses/clipfrac",
    "explained_variance": "losses/explained_variance",
    "steps_per_second": "charts/SPS",
    "mean_return": "charts/episodic_return",
    "success_rate": "charts/success_rate",
}
"""PPO update stats -> TensorBoard tag under each worker's name (CleanRL's tags)."""


class RunDirError(RuntimeError):
    """A run directory is missing, incomplete or corrupt; the message says which file and why."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write `data` to `path` through a temporary sibling and a rename, with the user's umask
    applied to the file's mode (as ``open`` would)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def strict_json(data: Any) -> Any:
    """`data` with every non-finite float (NaN, inf) replaced by None, so that it is strict JSON."""
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, dict):
        return {k: strict_json(v) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [strict_json(v) for v in data]
    return data


def write_json(path: Path, data: Any) -> None:
    """Atomically write `data` as strict JSON (missing numbers as ``null``)."""
    text = json.dumps(strict_json(data), indent=2, sort_keys=True, allow_nan=False)
    atomic_write_bytes(path, (text + "\n").encode())


MAX_JSON_BYTES = 50_000_000
"""The largest JSON file of a run directory read (the biggest, eval.json of 100 episodes, is ~1 MB)."""


def read_json(path: Path) -> Any:
    """The JSON content of `path`; `RunDirError` naming it if it is missing, too large, not UTF-8,
    or not valid JSON."""
    if not path.is_file():
        raise RunDirError(f"{path} is missing")
    if path.stat().st_size > MAX_JSON_BYTES:
        raise RunDirError(f"{path} is larger than {MAX_JSON_BYTES} bytes: not a file flatland_tools wrote")
    try:
        return json.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise RunDirError(f"{path} is not UTF-8 text") from exc
    except (ValueError, RecursionError) as exc:  # JSONDecodeError, and too-long integers
        raise RunDirError(f"{path} is not valid JSON: {str(exc)[:200]}") from exc


def save_checkpoint(run_dir: Path, state: dict[str, Any], name: str = CHECKPOINT) -> Path:
    """Atomically write the checkpoint `name` (default ``checkpoints/last.pt``) of `run_dir`."""
    buffer = io.BytesIO()
    torch.save(state, buffer)
    path = run_dir / name
    atomic_write_bytes(path, buffer.getvalue())
    return path


def load_checkpoint(run_dir: Path, name: str = CHECKPOINT) -> dict[str, Any]:
    """Load the checkpoint `name` (default ``checkpoints/last.pt``) with ``weights_only=True``; clear
    errors for missing or corrupt files."""
    path = run_dir / name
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
            for key in ("td_loss", "q_chosen", "q_max"):
                if key in row and math.isfinite(float(row[key])):
                    self._tb.add_scalar(f"manager/{key}", float(row[key]), step)
            self._tb.add_scalar(f"worker_success/{tag_name(row['macro_step'])}", float(row["worker_success"]), step)

    def write_worker_update(self, worker: str, update: dict[str, Any], env_steps: int) -> None:
        """One PPO update of `worker` as TensorBoard scalars ``<worker>/losses/...`` and
        ``<worker>/charts/...`` at the run's env-step count `env_steps`."""
        if self._tb is None:
            return
        for key, tag in WORKER_SCALARS.items():
            value = update.get(key)
            if isinstance(value, int | float) and math.isfinite(value):
                self._tb.add_scalar(f"{tag_name(worker)}/{tag}", float(value), env_steps)

    def truncate_after(self, iteration: int) -> None:
        """Drop rows past `iteration` (after a resume from an older checkpoint)."""
        self._fh.close()
        rows = read_metrics(self.path.parent, drop_damaged=True)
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


def tag_name(label: str) -> str:
    """A macro-step label or worker key as a TensorBoard tag part: ``right.hand_to_crossbar.1``."""
    return label.replace(" -> ", "_to_").replace(" @ ", "@").replace(" ", "_")


def read_metrics(run_dir: Path, drop_damaged: bool = False) -> list[dict[str, str]]:
    """The rows of ``metrics.csv``; a damaged file (not UTF-8 text, a row without a whole-number
    ``iteration``) raises `RunDirError`, or with `drop_damaged` loses those rows (with a warning)."""
    path = run_dir / METRICS
    if not path.is_file():
        raise RunDirError(f"{path} is missing")
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
    except (UnicodeDecodeError, csv.Error) as exc:
        if not drop_damaged:
            raise RunDirError(f"{path} is damaged: {str(exc)[:200]}") from exc
        print(f"warning: {path} is damaged ({str(exc)[:100]}); starting it anew", file=sys.stderr)
        return []
    good = [r for r in rows if str(r.get("iteration", "")).isdigit()]
    if len(good) < len(rows):
        if not drop_damaged:
            raise RunDirError(f"{path} is damaged: {len(rows) - len(good)} row(s) without a whole-number iteration")
        print(f"warning: {path}: dropped {len(rows) - len(good)} damaged row(s)", file=sys.stderr)
    return good


# -- one writer per run directory ------------------------------------------------------------------

LOCK = ".lock"


class RunLockedError(RunDirError):
    """Another live process writes this run directory."""


class RunLock:
    """``RUN_DIR/.lock`` holding the writer's pid, host and start time: a second trainer (or a
    resume, or a sweep trial) on the same directory is refused while the owner lives; the lock of
    an owner that died on this host (kill -9, out of memory) is taken over."""

    def __init__(self, run_dir: Path) -> None:
        self.path = run_dir / LOCK
        self.owned = False

    def acquire(self) -> RunLock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        me = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.time()}
        for _ in range(3):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666 & ~_umask())
            except FileExistsError:
                owner = self._owner()
                if owner is not None and _alive(owner):
                    raise RunLockedError(
                        f"{self.path.parent} is being written by pid {owner['pid']} on {owner['host']} "
                        f"(since {time.strftime('%Y-%m-%d %H:%M:%S', time.localtime(owner.get('started', 0)))}); "
                        f"wait for it to finish, or if that process is gone, delete {self.path}"
                    ) from None
                self.path.unlink(missing_ok=True)  # a dead owner's lock: take it over
                _remove_stale_temporaries(self.path.parent)
                continue
            with os.fdopen(fd, "w") as fh:
                json.dump(me, fh)
            self.owned = True
            return self
        raise RunLockedError(f"could not take the lock {self.path}: another process keeps taking it")

    def _owner(self) -> dict[str, Any] | None:
        try:
            owner = json.loads(self.path.read_text())
        except (OSError, ValueError):
            return None  # half-written or unreadable: treated as stale
        return owner if isinstance(owner, dict) and isinstance(owner.get("pid"), int) else None

    def release(self) -> None:
        if self.owned:
            self.path.unlink(missing_ok=True)
            self.owned = False

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def _remove_stale_temporaries(run_dir: Path) -> None:
    """Delete the ``.<name>.<random>.tmp`` files a writer killed mid-write left (its files are whole)."""
    for folder in (run_dir, run_dir / "checkpoints"):
        for path in folder.glob(".*.tmp"):
            path.unlink(missing_ok=True)


def _alive(owner: dict[str, Any]) -> bool:
    """Whether the lock's owner may still run: another host's owner always counts as alive."""
    if owner.get("host") != socket.gethostname():
        return True
    if owner["pid"] == os.getpid():
        return False
    try:
        os.kill(owner["pid"], 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return _not_a_zombie(owner["pid"])


def _not_a_zombie(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[-1].split()[0] != "Z"
    except OSError:
        return True


# -- the run's own copy of its scene -----------------------------------------------------------------

SCENE = "scene.json"


def store_scene(run_dir: Path, scene: str) -> str:
    """Write the content of `scene` (a preset name or file) to ``RUN_DIR/scene.json``; returns its
    sha256, which ``config.json`` records as ``scene_sha256``."""
    from flatland_tools.spec import resolve_scene
    from flatland_tools.spec.serialize import dumps

    text = dumps(resolve_scene(scene))
    atomic_write_bytes(run_dir / SCENE, text.encode())
    return hashlib.sha256(text.encode()).hexdigest()


def name_recorded_scene(state: dict[str, Any], recorded: str) -> None:
    """A checkpoint written after a resume names a run's own copy of its scene (an absolute path,
    perhaps of another mount): name the scene `recorded` (``config.json``'s) in `state` instead."""
    config = state.get("config")
    if isinstance(config, dict) and isinstance(config.get("scene"), str) and Path(config["scene"]).name == SCENE:
        config["scene"] = recorded


def run_scene(run_dir: Path, scene: str, warn: Callable[[str], object] | None = None) -> str:
    """The scene a run simulates: its own copy ``RUN_DIR/scene.json`` when there is one (with a
    warning through `warn` if `scene`, the original, now has other content), else `scene`."""
    from flatland_tools.spec import resolve_scene
    from flatland_tools.spec.serialize import dumps

    copy = run_dir / SCENE
    if not copy.is_file():
        return scene
    try:
        changed = dumps(resolve_scene(scene)) != copy.read_text()
    except (OSError, ValueError, TypeError, KeyError):
        changed = True
    if changed and warn is not None:
        warn(f"warning: scene {scene!r} changed (or is gone) since the run started; using the run's copy {copy}")
    return str(copy.resolve())
