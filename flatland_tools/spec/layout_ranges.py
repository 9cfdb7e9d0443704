"""The three disjoint ranges of layout seeds, named once for the whole package.

A layout is what ``World.reset(np.random.default_rng(seed))`` (or an env's ``reset(seed=seed)``)
draws: tool and target positions. Every seeded reset belongs to one range:

* `TRAINING`: drawn by a run's own generator (PPO's envs, worker runs, DAgger, the start states a
  student's own sequence reaches). Only training reads these.
* `VALIDATION`: fixed; the pipeline's automatic choices (which way home, keep or undo a phase,
  keep a distillation stage, when to stop) are measured here.
* `TEST`: fixed; reporting only (``flatland-eval``'s default, the tables). Nothing that trains or
  chooses reads it.

Episode ``i`` of a validation or test evaluation uses seed ``start + i``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LayoutRange:
    """Seeds ``start`` (inclusive) to ``stop`` (exclusive) of one use."""

    name: str
    start: int
    stop: int

    def seed(self, index: int) -> int:
        """The seed of episode `index` of an evaluation in this range."""
        if not 0 <= index < self.stop - self.start:
            raise ValueError(f"{self.name} layout index must be in [0, {self.stop - self.start}), got {index}")
        return self.start + index

    def draw(self, rng: np.random.Generator, span: int = 1024) -> int:
        """A seed drawn uniformly with `rng` such that it and the next ``span - 1`` seeds (a vector
        env's, or a worker's k runs) all lie in this range."""
        return int(rng.integers(self.start, self.stop - span + 1))

    def __contains__(self, seed: object) -> bool:
        return isinstance(seed, int) and self.start <= seed < self.stop


TRAINING = LayoutRange("training", 0, 1_000_000_000)
VALIDATION = LayoutRange("validation", 1_000_000_000, 1_500_000_000)
TEST = LayoutRange("test", 1_500_000_000, 2_000_000_000)
RANGES = (TRAINING, VALIDATION, TEST)


def range_of(seed: int) -> LayoutRange | None:
    """The range `seed` belongs to (None outside all three)."""
    return next((r for r in RANGES if seed in r), None)
