"""Time one worker training chunk of the hierarchy, synchronous against overlapped PPO.

`HRLTrainer.train_worker` trains a worker for `worker_steps` env steps per chunk, with
`train_ppo` or, with ``overlap_worker_rollouts``, with `OverlappedPPO` (a collector process steps
the envs while this one updates; the process starts anew each chunk). This script times whole
chunks, process start included, for the quick profile's first sub-task (``right.hand ->
crossbar.1``), alternating the two ways so that load drift hits both alike, and prints the median
chunk time, env steps per second and the ratio overlapped / synchronous for each input.

    .venv/bin/python benchmarks/worker_chunks.py [--inputs vision+proprio state] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

from flatland_tools.agents.hierarchy.trainer import HRLTrainer, profile_config

MACRO_STEP = "right.hand -> crossbar.1"


def chunk_seconds(inputs: str, overlapped: bool, worker_steps: int) -> float:
    """Seconds for one `train_worker` chunk of a fresh worker (the first chunk builds the envs too)."""
    trainer = HRLTrainer(
        profile_config("quick", inputs=inputs, worker_steps=worker_steps, overlap_worker_rollouts=overlapped)
    )
    macro = next(m for m in trainer.macro_steps if m.label == MACRO_STEP)
    worker = trainer.worker(macro, trainer.root)
    start = time.perf_counter()
    stats = trainer.train_worker(worker, None)
    elapsed = time.perf_counter() - start
    assert stats["global_step"] == worker_steps, stats["global_step"]
    return elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--inputs", nargs="+", default=["vision+proprio", "state"])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--worker-steps", type=int, default=8192, help="env steps per chunk (quick profile: 8192)")
    args = parser.parse_args()
    for inputs in args.inputs:
        times: dict[bool, list[float]] = {False: [], True: []}
        for _ in range(args.repeats):
            for overlapped in (False, True):
                times[overlapped].append(chunk_seconds(inputs, overlapped, args.worker_steps))
        sync, over = statistics.median(times[False]), statistics.median(times[True])
        print(
            f"{inputs:>15}: synchronous {sync:6.1f} s ({args.worker_steps / sync:7.0f} steps/s), "
            f"overlapped {over:6.1f} s ({args.worker_steps / over:7.0f} steps/s); "
            f"overlapped/synchronous speed {sync / over:.2f} (median of {args.repeats}; "
            f"all: {[round(t, 1) for t in times[False]]} / {[round(t, 1) for t in times[True]]})"
        )


if __name__ == "__main__":
    main()
