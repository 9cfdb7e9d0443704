"""The live view of a sweep: one line per trial (stage, decisions, env steps, elapsed, ETA).

A Ray Tune callback in the driver, fed by the trials' reports. On a terminal each trial is a
refreshed line (tqdm); otherwise (a log file, CI) a line is printed when a trial's stage or status
changes, and every `LiveView.every_s` seconds for the running ones.
"""

from __future__ import annotations

import logging
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from ray.tune import Callback

from flatland_tools.sweep.attempts import Attempts


class QuietTrialFailures(logging.Filter):
    """Drops Tune's traceback of a failed trial from the terminal (the live view prints the trial's
    own one-line error; Tune keeps the traceback in ``ray/tune/<trial>/error.txt``)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not record.getMessage().startswith("Trial task failed")


def clock(seconds: float) -> str:
    """``1:02:03`` / ``02:03`` for a duration in seconds (s)."""
    seconds = max(0, int(seconds))
    hours, rest = divmod(seconds, 3600)
    return f"{hours}:{rest // 60:02d}:{rest % 60:02d}" if hours else f"{rest // 60:02d}:{rest % 60:02d}"


class LiveView(Callback):
    """One line per trial of `names`; `max_failures` as in the sweep's ``FailureConfig``; a failed
    attempt's error is read from ``sweep_dir/attempts/<trial>.json``."""

    def __init__(self, names: list[str], max_failures: int, sweep_dir: str, every_s: float = 30.0) -> None:
        self.names, self.max_failures, self.every_s = list(names), max_failures, every_s
        self.sweep_dir = sweep_dir
        self.state: dict[str, dict[str, Any]] = {n: {"status": "pending", "stage": "-"} for n in names}
        self._bars: dict[str, Any] | None = None
        self._printed: dict[str, tuple[str, str]] = {}
        self._last_print: dict[str, float] = {}

    def __getstate__(self) -> dict[str, Any]:
        # Tune stores its callbacks with the experiment; terminal handles stay out of it
        return {**self.__dict__, "_bars": None}

    # Tune's events

    def on_trial_start(self, iteration: int, trials: list, trial: Any, **info: Any) -> None:
        self._update(trial, status="running")

    def on_trial_result(self, iteration: int, trials: list, trial: Any, result: dict, **info: Any) -> None:
        fields = {k: result.get(k) for k in ("stage", "decisions", "env_steps", "elapsed_s", "wall_s", "attempt")}
        if result.get("finished"):
            fields["status"] = "done"
        self._update(trial, **{k: v for k, v in fields.items() if v is not None})

    def on_trial_recover(self, iteration: int, trials: list, trial: Any, **info: Any) -> None:
        self._say(f"{self._name(trial)}: failure {trial.num_failures}/{self.max_failures + 1}, retrying: ", trial)
        self._update(trial, status="retrying")

    def on_trial_error(self, iteration: int, trials: list, trial: Any, **info: Any) -> None:
        self._say(f"{self._name(trial)}: failed for good: ", trial)
        self._update(trial, status="failed")

    def on_trial_complete(self, iteration: int, trials: list, trial: Any, **info: Any) -> None:
        self._update(trial, status="done")

    def on_experiment_end(self, trials: list, **info: Any) -> None:
        for bar in (self._bars or {}).values():
            bar.close()
        self._bars = None

    # the lines

    def line(self, name: str) -> str:
        s = self.state[name]
        width = max(len(n) for n in self.names)
        parts = [f"{name:<{width}}", f"{s['status']:<9}", f"stage {s.get('stage', '-'):<9}"]
        parts.append(f"decisions {s.get('decisions', 0):>5}")
        parts.append(f"env steps {s.get('env_steps', 0):>10,}")
        parts.append(f"elapsed {clock(s.get('elapsed_s', 0))}")
        if s["status"] not in ("done", "failed"):
            parts.append(f"ETA {self.eta(name)}")
        return "  ".join(parts)

    def eta(self, name: str) -> str:
        """Time left, estimated from the wall-clock of the trials finished so far ("?" before one)."""
        finished = [s["elapsed_s"] for s in self.state.values() if s["status"] == "done" and s.get("elapsed_s")]
        if not finished:
            return "?"
        left = sum(finished) / len(finished) - self.state[name].get("elapsed_s", 0)
        return f"~{clock(left)}" if left > 0 else "soon"

    def _say(self, prefix: str, trial: Any) -> None:
        """Print `prefix` and the trial's last error (one line, above the bars on a terminal)."""
        error = Attempts(Path(self.sweep_dir) / "attempts" / f"{self._name(trial)}.json").last_error()
        text = prefix + (error or str(getattr(trial, "error_message", None) or "see ray/tune/<trial>/error.txt"))
        if self._bars is not None:
            from tqdm import tqdm

            tqdm.write(text, file=sys.stderr)
        else:
            print(text, file=sys.stderr, flush=True)

    def _name(self, trial: Any) -> str:
        return trial.config["trial"]["name"]

    def _update(self, trial: Any, **fields: Any) -> None:
        name = self._name(trial)
        if name not in self.state:
            return
        self.state[name].update(fields)
        if sys.stderr.isatty():
            self._draw(name)
        else:
            self._print(name)

    def _draw(self, name: str) -> None:
        if self._bars is None:
            from tqdm import tqdm

            width = shutil.get_terminal_size((120, 24)).columns  # a terminal that says 0 columns gets 80
            self._bars = {
                n: tqdm(position=i, bar_format="{desc}", desc=self.line(n), file=sys.stderr, ncols=width)
                for i, n in enumerate(self.names)
            }
        self._bars[name].set_description_str(self.line(name))

    def _print(self, name: str) -> None:
        s, now = self.state[name], time.monotonic()
        key = (str(s["status"]), str(s.get("stage")))
        if self._printed.get(name) == key and now - self._last_print.get(name, 0.0) < self.every_s:
            return
        self._printed[name], self._last_print[name] = key, now
        print(self.line(name), file=sys.stderr, flush=True)
