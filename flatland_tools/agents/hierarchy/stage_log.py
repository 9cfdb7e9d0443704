"""``stage.json``, a run directory's record of the pipeline: the stage in progress and its state so
far, and what each finished stage gave (read by ``--resume`` and the reports)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from flatland_tools import runs

STAGE_FILE = "stage.json"
STAGES = ("discover", "polish", "practice", "distill", "evaluate", "done")
"""The pipeline's stages in order (``done`` once the evaluation is written)."""


@dataclasses.dataclass
class StageLog:
    """``stage.json``: the stage in progress, what each finished stage gave, and a phase's state."""

    stage: str = "discover"
    finished: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    """Stage -> its summary (wall_s, env_steps, and what it measured)."""
    phase: dict[str, Any] = dataclasses.field(default_factory=dict)
    """The stage in progress: rounds done, best validation, validations so far."""
    wall_s: dict[str, float] = dataclasses.field(default_factory=dict)
    """Stage -> seconds spent in it (over resumes, and over both attempts of a restarted run)."""
    attempts: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    """Earlier attempts of a restarted run: each one's seed, best validation, env steps and decisions
    used, and its finished stages' summaries (its state in `FIRST_ATTEMPT`)."""

    @classmethod
    def read(cls, out: Path) -> StageLog:
        """The record in `out`; `runs.RunDirError` naming the file if it is missing or damaged."""
        path = out / STAGE_FILE
        data = runs.read_json(path)
        if not isinstance(data, dict) or data.get("stage") not in STAGES:
            raise runs.RunDirError(f"{path} is damaged: it does not name a stage (one of {list(STAGES)})")
        parts = [data.get(key, {}) for key in ("finished", "phase", "wall_s")]
        attempts = data.get("attempts", [])
        if not all(isinstance(part, dict) for part in parts) or not isinstance(attempts, list):
            raise runs.RunDirError(
                f"{path} is damaged: 'finished', 'phase' and 'wall_s' must be objects, 'attempts' a list"
            )
        return cls(data["stage"], *(dict(part) for part in parts), list(attempts))

    def write(self, out: Path) -> None:
        runs.write_json(out / STAGE_FILE, dataclasses.asdict(self))
