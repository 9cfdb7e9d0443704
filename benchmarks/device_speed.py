"""Pixel PPO and distillation on the CPU against the GPU, in one run (``HRLConfig.device``).

Measured for each device (``cpu``, and ``cuda`` when torch sees a GPU), interleaved over
``--repeats`` so that load drift hits both alike, median shown:

* PPO: one worker training chunk (`HRLTrainer.train_worker`, synchronous `train_ppo`) of the
  quick profile's first sub-task (``right.hand -> crossbar.1``) with ``vision+proprio`` inputs
  (4 stacked 84x84 frames + proprio, the paper's network): env steps per second of the chunk
  (`train_ppo`'s own clock: acting, env steps and updates, not building the envs) and its wall time;
* distillation: the wall time of one DAgger stage for one macro-step (`distill_worker`,
  ``rounds`` rounds of ``steps`` labelled student steps each + the final epochs) into the same
  pixel network, from a state teacher: a fixed random MLP by default, or with ``--teacher RUN_DIR``
  the whole stage (`distill_trainer`, every macro-step of the run's sequence) from that run's
  state teacher (``checkpoints/teacher.pt``, else ``last.pt``).

Prints a table and the ratio cuda / cpu; without a GPU, the CPU figures and "no GPU: cuda not
measured". ``--quick`` shrinks everything to a few seconds of work (a smoke test of the script).

    .venv/bin/python benchmarks/device_speed.py [--quick] [--repeats 3] [--threads 1] [--teacher RUN_DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("TQDM_DISABLE", "1")  # the DAgger progress bars

import torch

from flatland_tools.agents.config import HRLConfig, deep_merge
from flatland_tools.agents.hierarchy.distill import DistillConfig, distill_trainer, distill_worker
from flatland_tools.agents.hierarchy.trainer import HRLTrainer, StateKeyPolicy, make_subtask_env, make_worker_net
from flatland_tools.agents.profiles import profile_config

MACRO_STEP = "right.hand -> crossbar.1"
FULL = {"worker_steps": 8192, "num_envs": 8, "num_steps": 128, "rounds": 2, "steps": 2048, "final_epochs": 2}
"""The quick profile's chunk (8 x 128 steps x 8 updates) and a 2-round stage of the pipeline's DAgger."""
QUICK = {"worker_steps": 128, "num_envs": 2, "num_steps": 32, "rounds": 2, "steps": 64, "final_epochs": 1}
"""A few seconds of work on one CPU core: the script's smoke test."""


def _config(device: str, size: dict[str, int], inputs: str = "vision+proprio") -> HRLConfig:
    ppo = {
        "num_envs": size["num_envs"],
        "num_steps": size["num_steps"],
        "minibatch_size": min(256, size["num_steps"] * size["num_envs"]),
    }
    return profile_config("quick", inputs=inputs, device=device, worker_steps=size["worker_steps"], ppo=ppo)


def ppo_chunk(device: str, size: dict[str, int]) -> dict[str, float]:
    """``steps_per_s`` (train_ppo's clock) and ``wall_s`` (the whole chunk, envs built) of one chunk."""
    trainer, macro = _trainer_and_macro(_config(device, size))
    worker = trainer.worker(macro, trainer.root)
    start = time.perf_counter()
    stats = trainer.train_worker(worker, None)
    _sync(device)
    return {"steps_per_s": stats["steps_per_second"], "wall_s": time.perf_counter() - start}


def _random_teacher(config: HRLConfig) -> torch.nn.Module:
    """A fixed state-input MLP on `config`'s device whose actions vary with the state (a fresh actor
    head is ~0)."""
    state_config = HRLConfig.from_dict({**config.to_dict(), "inputs": "state"})
    trainer, macro = _trainer_and_macro(state_config)
    env = make_subtask_env(state_config, macro, None)
    torch.manual_seed(0)
    net = make_worker_net(state_config, env)
    env.close()
    with torch.no_grad():
        net.actor_mean[-1].weight.normal_(0.0, 0.5)
    return StateKeyPolicy(net).to(trainer.device)


def _trainer_and_macro(config: HRLConfig) -> tuple[HRLTrainer, Any]:
    trainer = HRLTrainer(config)
    return trainer, next(m for m in trainer.macro_steps if m.label == MACRO_STEP)


def distill_stage(device: str, size: dict[str, int], teacher_run: Path | None) -> dict[str, float]:
    """``wall_s`` of one DAgger stage (one macro-step, or the run's whole sequence with `teacher_run`)."""
    dcfg = DistillConfig(
        rounds=size["rounds"],
        steps_per_round=size["steps"],
        num_envs=size["num_envs"],
        final_epochs=size["final_epochs"],
        buffer_size=max(512, size["rounds"] * size["steps"]),
        stop_success=2.0,  # never stop early: every device does the same work
    )
    start = time.perf_counter()
    if teacher_run is not None:
        from flatland_tools import runs
        from flatland_tools.agents.hierarchy.checkpoint import load_trainer

        name = "checkpoints/teacher.pt" if (teacher_run / "checkpoints/teacher.pt").is_file() else runs.CHECKPOINT
        teacher = load_trainer(runs.load_checkpoint(teacher_run, name), device=device)
        start = time.perf_counter()
        distill_trainer(teacher, "vision+proprio", dcfg, log=lambda message: None)
    else:
        config = _config(device, size)
        teacher = _random_teacher(config)
        trainer, macro = _trainer_and_macro(config)
        student = trainer.worker(macro, trainer.root)
        start = time.perf_counter()
        distill_worker(config, macro, None, teacher, student, dcfg)
    _sync(device)
    return {"wall_s": time.perf_counter() - start}


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def _warm_up(device: str) -> None:
    """CUDA's context, kernels and cuDNN's choice of convolutions are set up once, outside the clocks."""
    if device.startswith("cuda"):
        ppo_chunk(device, QUICK)
        distill_stage(device, QUICK, None)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a few seconds of work (a smoke test of the script)")
    parser.add_argument("--repeats", type=int, default=None, help="interleaved runs per device (default 3; --quick 1)")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (the config's torch_threads: 1)")
    parser.add_argument("--teacher", type=Path, default=None, metavar="RUN_DIR", help="time a real stage from this run")
    parser.add_argument("--json", type=Path, default=None, metavar="FILE", help="also write the figures here")
    args = parser.parse_args()
    size = QUICK if args.quick else FULL
    repeats = args.repeats or (1 if args.quick else 3)
    torch.set_num_threads(max(1, args.threads))
    devices = ["cpu", *(["cuda"] if torch.cuda.is_available() else [])]
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    print(
        f"torch {torch.__version__}, {platform.processor() or platform.machine()}, {args.threads} CPU thread(s), "
        f"GPU: {gpu or 'none'}; PPO chunk {size['worker_steps']} steps ({size['num_envs']} envs x "
        f"{size['num_steps']}), DAgger {size['rounds']} rounds x {size['steps']} steps + {size['final_epochs']} "
        f"final epochs; {repeats} repeat(s)"
    )
    for device in devices:
        _warm_up(device)
    samples: dict[str, dict[str, list[float]]] = {
        d: {"steps_per_s": [], "ppo_wall_s": [], "distill_s": []} for d in devices
    }
    for _ in range(repeats):
        for device in devices:
            ppo = ppo_chunk(device, size)
            samples[device]["steps_per_s"].append(ppo["steps_per_s"])
            samples[device]["ppo_wall_s"].append(ppo["wall_s"])
            samples[device]["distill_s"].append(distill_stage(device, size, args.teacher)["wall_s"])
    result = {d: {k: statistics.median(v) for k, v in s.items()} for d, s in samples.items()}
    print(f"{'device':>7} | {'PPO steps/s':>11} | {'PPO chunk s':>11} | {'distill stage s':>15}")
    for device, r in result.items():
        print(f"{device:>7} | {r['steps_per_s']:11.0f} | {r['ppo_wall_s']:11.1f} | {r['distill_s']:15.1f}")
    if "cuda" in result:
        cpu, cuda = result["cpu"], result["cuda"]
        print(
            f"cuda / cpu: PPO {cuda['steps_per_s'] / cpu['steps_per_s']:.2f}x the steps/s, "
            f"distillation stage {cpu['distill_s'] / cuda['distill_s']:.2f}x as fast"
        )
    else:
        print("no GPU: cuda not measured")
    if args.json is not None:
        record = {"size": size, "repeats": repeats, "threads": args.threads, "gpu": gpu, "median": result}
        args.json.write_text(json.dumps(deep_merge(record, {"samples": samples}), indent=2) + "\n")


if __name__ == "__main__":
    main()
