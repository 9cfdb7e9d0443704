"""Episode media: film strips (PNG) and animations (GIF/MP4 through imageio), written atomically."""

from __future__ import annotations

import importlib.util
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import imageio.v3 as iio
import numpy as np


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _atomic_write(path: Path, write) -> Path:
    """`write(tmp)` to a temporary sibling, then rename it to `path`, with the user's umask applied
    to the file's mode (as ``open`` would; ``mkstemp`` alone makes it 0600)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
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
    """A GIF (or any format imageio infers from the suffix; ``.mp4``: `write_video`) of `frames`."""
    path = Path(path)
    if path.suffix.lower() == ".mp4":
        return write_video(frames, path, fps)
    stack = np.stack(list(frames))
    duration_ms = 1000.0 / fps
    return _atomic_write(path, lambda tmp: iio.imwrite(tmp, stack, extension=path.suffix, duration=duration_ms, loop=0))


def write_video(frames: Sequence[np.ndarray], path: str | os.PathLike[str], fps: float = 20.0) -> Path:
    """An H.264 MP4 of `frames` (H, W, 3) uint8 at `fps` frames per second, through imageio's FFMPEG
    plugin (the ``imageio-ffmpeg`` package); odd sizes are padded by one white row/column (yuv420p
    needs even ones). ``ModuleNotFoundError`` saying what to install if the plugin is missing."""
    if importlib.util.find_spec("imageio_ffmpeg") is None:  # the plugin's ffmpeg binary
        raise ModuleNotFoundError('MP4 video needs imageio-ffmpeg: pip install "imageio-ffmpeg>=0.5,<1"')
    stack = np.stack(list(frames))
    _, h, w, _ = stack.shape
    if h % 2 or w % 2:
        stack = np.pad(stack, ((0, 0), (0, h % 2), (0, w % 2), (0, 0)), constant_values=255)
    return _atomic_write(
        Path(path),
        lambda tmp: iio.imwrite(tmp, stack, plugin="FFMPEG", fps=fps, codec="libx264", macro_block_size=2),
    )
