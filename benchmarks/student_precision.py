"""What a pixel student's training minibatch costs in float32 and under bfloat16 autocast, on one core.

Distillation's time is nearly all the students' imitation training (`benchmarks/distill_profile.py`).
This times one training step (forward, backward, Adam) of the worker network on a minibatch of the
distillation's size with the `quick` profile's 2 stacked frames, in both precisions
(`pipeline.distill_precision`), alternating them `--rounds` times, and prints the medians and the
bfloat16/float32 ratio of each round, measured in the same run. bfloat16 is fast only on CPUs with
AVX512-BF16 or AMX (``lscpu | grep -o 'avx512_bf16\\|amx'``).

    .venv/bin/python benchmarks/student_precision.py [--rounds 3] [--repeats 15] [--batch 128]
"""

from __future__ import annotations

import argparse
import statistics

import torch
from student_frames import step_seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3, help="alternations of the two precisions")
    parser.add_argument("--repeats", type=int, default=15, help="timed training steps per measurement")
    parser.add_argument("--batch", type=int, default=128, help="minibatch size (distillation's: 128)")
    parser.add_argument("--frames", type=int, default=2, help="stacked frames (the quick profile's: 2)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    for inputs, use_proprio in (("vision+proprio", True), ("vision", False)):
        ratios = []
        for _ in range(args.rounds):
            f32, bf16 = (
                step_seconds(args.frames, use_proprio, args.batch, args.repeats, precision)
                for precision in ("float32", "bfloat16")
            )
            ratios.append(bf16 / f32)
            print(f"{inputs:15s} float32 {f32 * 1000:6.1f} ms, bfloat16 {bf16 * 1000:6.1f} ms: {bf16 / f32:.2f}x")
        print(f"{inputs:15s} median bfloat16/float32: {statistics.median(ratios):.2f}x")


if __name__ == "__main__":
    main()
