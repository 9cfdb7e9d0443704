"""Small helpers shared by the tutorials: the budget switch, the output folder, saving figures."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any


def tutorial_setup(name: str) -> tuple[bool, Path]:
    """(small budget?, output folder) for tutorial `name`.

    ``FLATLAND_TUTORIAL_BUDGET=small`` selects the CI budget (anything else, or unset, the full one);
    ``FLATLAND_TUTORIAL_OUT`` (default ``tutorials/_out``) holds one sub-folder per tutorial.
    """
    budget = os.environ.get("FLATLAND_TUTORIAL_BUDGET", "full")
    out = Path(os.environ.get("FLATLAND_TUTORIAL_OUT", Path("tutorials") / "_out")) / name
    out.mkdir(parents=True, exist_ok=True)
    print("budget:", budget, "| outputs in", out)
    return budget == "small", out


def show(fig: Any, path: Path) -> None:
    """Save a matplotlib figure as a PNG at `path` and show it inline (a no-op when headless)."""
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.show()
    plt.close(fig)
