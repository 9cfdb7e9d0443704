"""Fig. 4: smoothed worker reward per sub-task over training (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def smooth(values: list[float], window: int = 5) -> np.ndarray:
    """Trailing moving average that ignores NaNs."""
    x = np.asarray(values, dtype=float)
    out = np.full_like(x, np.nan)
    for i in range(len(x)):
        chunk = x[max(0, i - window + 1) : i + 1]
        chunk = chunk[~np.isnan(chunk)]
        if chunk.size:
            out[i] = chunk.mean()
    return out


def reward_curves(curves: dict[str, list[float]], path: Path, title: str) -> Path:
    """One line per sub-task: mean episode reward of each PPO training chunk (x: chunk index)."""
    fig, ax = plt.subplots(figsize=(7, 4), dpi=120)
    for label, values in curves.items():
        if values:
            ax.plot(np.arange(1, len(values) + 1), smooth(values), label=label)
    ax.set_xlabel("training chunk (epoch)")
    ax.set_ylabel("smoothed episode reward")
    ax.set_title(title)
    if curves:
        ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(path)
    return path
