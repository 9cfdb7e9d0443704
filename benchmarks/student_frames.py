"""What a pixel student's training minibatch costs with 4, 2 or 1 stacked frames, on one core.

Distillation's time is nearly all the students' imitation training (`benchmarks/distill_profile.py`),
and the first convolution's work grows with the stacked frames (3 channels each). This times one
training step (forward, backward, Adam) of the worker network on a minibatch of the distillation's
size, for each frame count and both pixel inputs, and prints the medians and their ratio to 4 frames
measured in the same run.

    .venv/bin/python benchmarks/student_frames.py [--repeats 15] [--batch 128]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
import torch.nn.functional as F

from flatland_tools.agents.networks import WorkerNet

PROPRIO = 12  # joint angles and velocities of both arms, per frame


def step_seconds(frames: int, use_proprio: bool, batch: int, repeats: int) -> float:
    """Median seconds of one training step of a fresh `WorkerNet` on random images (2 warm-up steps)."""
    torch.manual_seed(0)
    net = WorkerNet(image_shape=(frames, 84, 84, 3), use_proprio=use_proprio, proprio_dim=PROPRIO * frames)
    optimizer = torch.optim.Adam(net.parameters(), lr=3e-4)
    obs = {
        "image": torch.randint(0, 256, (batch, frames, 84, 84, 3), dtype=torch.uint8),
        "proprio": torch.randn(batch, PROPRIO * frames),
    }
    target = torch.randn(batch, 6)
    times = []
    for _ in range(repeats + 2):
        start = time.perf_counter()
        mean, _ = net(obs)
        loss = F.mse_loss(mean, target)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        times.append(time.perf_counter() - start)
    return statistics.median(times[2:])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15, help="timed training steps per setting")
    parser.add_argument("--batch", type=int, default=128, help="minibatch size (distillation's: 128)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    for inputs, use_proprio in (("vision+proprio", True), ("vision", False)):
        base = step_seconds(4, use_proprio, args.batch, args.repeats)
        for frames in (4, 2, 1):
            seconds = base if frames == 4 else step_seconds(frames, use_proprio, args.batch, args.repeats)
            ratio = seconds / base
            print(f"{inputs:15s} {frames} frames: {seconds * 1000:6.1f} ms per minibatch, {ratio:.2f}x of 4 frames")


if __name__ == "__main__":
    main()
