"""Episode media: film strips (PNG) and animations (GIF/MP4 through imageio), written atomically."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import imageio.v3 as iio
import numpy as np


def _atomic_write(path: Path, write) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def pick_frames(frames: Sequence[np.ndarray], count: int) -> list[np.ndarray]:
    """`count` frames evenly spaced from first to last."""
    if not frames:
        raise ValueError("no frames to pick from")
    idx = np.linspace(0, len(frames) - 1, num=min(count, len(frames))).round().astype(int)
    return [frames[i] for i in idx]


def film_strip(frames: Sequence[np.ndarray], count: int = 8, columns: int = 4, gap: int = 4) -> np.ndarray:
    """A grid of `count` evenly spaced frames (H, W, 3) uint8 with white gaps, as in the paper's Fig. 5."""
    chosen = pick_frames(frames, count)
    h, w, _ = chosen[0].shape
    rows = -(-len(chosen) // columns)
    cols = min(columns, len(chosen))
    sheet = np.full((rows * h + (rows - 1) * gap, cols * w + (cols - 1) * gap, 3), 255, np.uint8)
    for i, frame in enumerate(chosen):
        r, c = divmod(i, columns)
        sheet[r * (h + gap) : r * (h + gap) + h, c * (w + gap) : c * (w + gap) + w] = frame
    return sheet


def write_png(image: np.ndarray, path: str | os.PathLike[str]) -> Path:
    return _atomic_write(Path(path), lambda tmp: iio.imwrite(tmp, image, extension=".png"))


def write_animation(frames: Sequence[np.ndarray], path: str | os.PathLike[str], fps: float = 10.0) -> Path:
    """A GIF (or any format imageio infers from the suffix) of `frames`."""
    path = Path(path)
    stack = np.stack(list(frames))
    duration_ms = 1000.0 / fps
    return _atomic_write(path, lambda tmp: iio.imwrite(tmp, stack, extension=path.suffix, duration=duration_ms, loop=0))
