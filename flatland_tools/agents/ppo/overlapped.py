"""PPO that collects the next rollout while it learns from the last one: two processes, two cores.

Synchronous PPO (:func:`~flatland_tools.agents.ppo.train.train_ppo`) steps the envs, acts and updates one
after the other, so one env step costs ``1/env + 1/acting + epochs/update`` seconds at best. Here a
spawned *collector* process owns the vector env and a copy of the network and fills one of two
shared-memory :class:`RolloutBuffer` s while the caller's process (the *learner*) runs
:func:`~flatland_tools.agents.ppo.train.ppo_update` on the other. With one torch thread each, the cost of
a step falls to about ``max(1/env + 1/acting, epochs/update)``: the update's compute limit.

The price is a policy lag of one update: rollout ``k + 1`` is collected with the weights from
before update ``k``. The loss still takes its ratio against the log-probabilities the collector
stored, so the clipped objective is a trust region around the policy that really acted (as in
APPO and Sample Factory); GAE uses that policy's values. ``tests/agents/test_overlapped_ppo.py``
checks the lag by hand and that the toy task is still learnt.

Devices: the collector always acts on the CPU (its own copy of the network, shared-memory
buffers); the learner updates on the net's device. For a GPU net each rollout is copied to the
device once, before its update (about 90 MB for 8 x 128 stacked 84x84 frames), and the weights are
copied back to the collector's shared slots once per update.

    with OverlappedPPO(make_env, net, PPOConfig()) as ppo:   # spawns the collector, builds the envs
        result = ppo.learn(100_000)                           # same result dict as train_ppo
"""

from __future__ import annotations

import copy
import math
import os
import pickle
import queue
import time
import traceback
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch
import torch.multiprocessing as mp
from torch import nn

from flatland_tools.agents.buffers import RolloutBuffer
from flatland_tools.agents.devices import module_device
from flatland_tools.agents.ppo.rollout import RolloutCarry, collect_rollout, make_vec_env, seeded_generator
from flatland_tools.agents.ppo.train import PPOConfig, ppo_update
from flatland_tools.agents.processes import exit_with_parent

__all__ = ["OverlappedPPO"]

_POLL_S = 1.0  # how often the learner checks that the collector is still alive while waiting


def _collector_main(
    env_fn: Callable[[], gym.Env],
    num_envs: int,
    net: nn.Module,
    buffers: list[RolloutBuffer],
    weights: list[dict[str, torch.Tensor]],
    config: PPOConfig,
    commands: Any,
    results: Any,
    parent_pid: int | None = None,
) -> None:
    """The collector process: build the envs, then fill ``buffers[i]`` with the weights in ``weights[j]``
    for every ``(i, j)`` command until ``None``. Replies ``("ready",)``, ``("rollout", i, global_step,
    episodes)`` or ``("error", traceback)``. It ends with its parent (`exit_with_parent`)."""
    if parent_pid is not None:
        exit_with_parent(parent_pid)
    torch.set_num_threads(1)
    envs = None
    try:
        envs = make_vec_env(env_fn, num_envs)
        generator = seeded_generator(config.seed)
        carry = RolloutCarry.start(envs, config.seed)
        net.eval()
        results.put(("ready",))
        while (command := commands.get()) is not None:
            buffer_index, weights_index = command
            net.load_state_dict(weights[weights_index])
            collect_rollout(envs, net, buffers[buffer_index], carry, config.gamma, config.gae_lambda, generator)
            episodes = {k: list(v) for k, v in carry.episodes.items()}
            for v in carry.episodes.values():
                v.clear()
            results.put(("rollout", buffer_index, carry.global_step, episodes))
    except BaseException:  # every failure must reach the learner, which raises it
        results.put(("error", traceback.format_exc()))
    finally:
        if envs is not None:
            envs.close()


class OverlappedPPO:
    """PPO with one collector process that acts while the caller learns (see the module docstring).

    Args:
        env_fn: builds one env (``Box`` actions; ``Box`` or ``Dict`` observations). It is sent to a
            spawned process, so it must be picklable: a module-level function, class or
            ``functools.partial`` of one, not a lambda or a local function.
        net: actor-critic trained in place (``get_value``, ``get_action_and_value``) on its own
            device; the collector acts with a CPU copy of it.
        config: :class:`PPOConfig`; ``num_envs`` envs of ``num_steps`` steps per rollout.
        optimizer: continue with an existing optimizer over ``net``'s parameters (else a new Adam).

    The collector starts (and builds its envs) in ``__init__``; :meth:`learn` may be called more
    than once and the envs go on where they were; :meth:`close` (or ``with``) stops the process.
    """

    def __init__(
        self,
        env_fn: Callable[[], gym.Env],
        net: nn.Module,
        config: PPOConfig | None = None,
        optimizer: torch.optim.Optimizer | None = None,
    ) -> None:
        self.config = cfg = config or PPOConfig()
        try:
            pickle.dumps(env_fn)
        except Exception as exc:
            raise TypeError(
                f"env_fn must be picklable (a module-level function, class or functools.partial of one, "
                f"not a lambda or a local function): the collector runs in a spawned process ({exc})"
            ) from exc
        self.device = module_device(net)
        probe = env_fn()
        obs_space, act_space = probe.observation_space, probe.action_space
        probe.close()
        if not isinstance(act_space, gym.spaces.Box):
            raise TypeError("OverlappedPPO supports Box (continuous) action spaces only")
        self.net = net
        self.buffers = [
            RolloutBuffer(cfg.num_steps, cfg.num_envs, obs_space, tuple(act_space.shape)).share_memory_()
            for _ in range(2)
        ]
        self._device_buffer = (  # where a rollout is copied for the learner's update (None: on the CPU)
            None
            if self.device.type == "cpu"
            else RolloutBuffer(cfg.num_steps, cfg.num_envs, obs_space, tuple(act_space.shape), self.device)
        )
        self._weights = [
            {k: v.detach().cpu().clone().share_memory_() for k, v in net.state_dict().items()} for _ in range(2)
        ]
        if optimizer is None:
            optimizer = torch.optim.Adam(net.parameters(), lr=cfg.learning_rate, eps=cfg.adam_eps)
        self.optimizer = optimizer
        self._generator = seeded_generator(None if cfg.seed is None else cfg.seed + 1, self.device)
        context = mp.get_context("spawn")
        self._commands, self._results = context.Queue(), context.Queue()
        self._process = context.Process(
            target=_collector_main,
            args=(env_fn, cfg.num_envs, copy.deepcopy(net).cpu(), self.buffers, self._weights, cfg),
            kwargs={"commands": self._commands, "results": self._results, "parent_pid": os.getpid()},
            daemon=True,
        )
        self._process.start()
        self._receive("ready")
        self.global_step = 0

    # ------------------------------------------------------------------ protocol

    def _receive(self, kind: str) -> tuple[Any, ...]:
        while True:
            try:
                message = self._results.get(timeout=_POLL_S)
            except queue.Empty:
                if not self._process.is_alive():
                    raise RuntimeError(f"the PPO collector process died (exit code {self._process.exitcode})") from None
                continue
            if message[0] == "error":
                self.close()
                raise RuntimeError(f"the PPO collector process failed:\n{message[1]}")
            if message[0] != kind:
                raise RuntimeError(f"PPO collector protocol: expected {kind!r}, got {message[0]!r}")
            return message

    def _collect_async(self, buffer_index: int) -> None:
        """Publish the current weights and ask for a rollout into ``buffers[buffer_index]``.

        Weights go to slot ``buffer_index`` too: the collector read that slot at the start of the
        rollout before last, which has finished, so no rollout can be reading it now."""
        with torch.no_grad():
            for name, value in self.net.state_dict().items():
                self._weights[buffer_index][name].copy_(value)
        self._commands.put((buffer_index, buffer_index))

    # ------------------------------------------------------------------ training

    def learn(
        self, total_steps: int, callback: Callable[[dict[str, Any]], bool | None] | None = None
    ) -> dict[str, Any]:
        """Train for about ``total_steps`` env steps (whole rollouts, at least one); the result dict of
        :func:`~flatland_tools.agents.ppo.train.train_ppo` (``global_step`` counts this call's steps only).

        ``callback`` gets each update's stats; returning ``False`` stops (the rollout in flight is
        awaited and dropped, so no process is left writing)."""
        cfg = self.config
        batch = cfg.num_envs * cfg.num_steps
        num_updates = max(1, int(total_steps) // batch)
        episodes: dict[str, list] = {"returns": [], "lengths": [], "end_steps": [], "success": []}
        updates: list[dict[str, Any]] = []
        step0 = self.global_step
        t_start = time.perf_counter()
        self._collect_async(0)
        _, _, collector_step, new = self._receive("rollout")
        for update in range(1, num_updates + 1):
            current = (update - 1) % 2
            in_flight = update < num_updates
            if in_flight:
                self._collect_async(1 - current)  # acts with the weights from before this update
            if cfg.anneal_lr:
                for g in self.optimizer.param_groups:
                    g["lr"] = cfg.learning_rate * (1.0 - (update - 1.0) / num_updates)
            self.net.train()
            rollout = self.buffers[current]
            if self._device_buffer is not None:
                rollout = self._device_buffer.copy_(rollout)
            stats = ppo_update(self.net, self.optimizer, rollout, cfg, self._generator)
            self.global_step += batch
            for k, v in new.items():
                episodes[k].extend(
                    v if k != "end_steps" else [s - collector_step + self.global_step - step0 for s in v]
                )
            ustats: dict[str, Any] = {
                "update": update,
                "global_step": self.global_step - step0,
                "learning_rate": float(self.optimizer.param_groups[0]["lr"]),
                **stats,
                "steps_per_second": (self.global_step - step0) / max(time.perf_counter() - t_start, 1e-9),
                "episodes": len(new["returns"]),
                "mean_return": float(np.mean(new["returns"])) if new["returns"] else math.nan,
                "success_rate": float(np.mean(new["success"])) if new["success"] else math.nan,
            }
            updates.append(ustats)
            stop = callback is not None and callback(ustats) is False
            if in_flight:
                _, _, collector_step, new = self._receive("rollout")
            if stop:
                break
        elapsed = time.perf_counter() - t_start
        steps = self.global_step - step0
        return {
            "global_step": steps,
            "time_s": elapsed,
            "steps_per_second": steps / max(elapsed, 1e-9),
            "episode_returns": episodes["returns"],
            "episode_lengths": episodes["lengths"],
            "episode_end_steps": episodes["end_steps"],
            "episode_success": episodes["success"],
            "updates": updates,
            "optimizer": self.optimizer,
        }

    # ------------------------------------------------------------------ lifetime

    def close(self) -> None:
        """Stop the collector process (idempotent)."""
        if self._process.is_alive():
            self._commands.put(None)
            self._process.join(timeout=10)
            if self._process.is_alive():
                self._process.terminate()
                self._process.join()

    def __enter__(self) -> OverlappedPPO:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
