"""PPO for the workers (continuous Gaussian actions), CleanRL-style, with pure update functions.

* :func:`compute_gae` -- generalised advantage estimation that bootstraps on truncation, not on
  termination.
* :func:`ppo_loss` -- clipped surrogate + value loss - entropy bonus.
* :func:`train_ppo` -- one plain training loop over a gymnasium vector env (``Box`` or ``Dict``
  observations, ``Box`` actions), with an actor-critic from :mod:`flatland_tools.agents.networks`.

Autoreset and truncation are handled in :mod:`flatland_tools.agents.ppo.rollout` (SAME_STEP preferred,
NEXT_STEP supported, DISABLED refused); the pure functions live in :mod:`flatland_tools.agents.ppo.update`.
Both are re-exported here.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from flatland_tools.agents.buffers import RolloutBuffer, obs_to_tensor
from flatland_tools.agents.ppo.rollout import (
    RolloutCarry,
    autoreset_mode,
    collect_rollout,
    make_vec_env,
    seeded_generator,
)
from flatland_tools.agents.ppo.update import compute_gae, masked_mean, ppo_loss

__all__ = [
    "PPOConfig",
    "RolloutCarry",
    "autoreset_mode",
    "collect_rollout",
    "compute_gae",
    "evaluate_policy",
    "make_vec_env",
    "masked_mean",
    "ppo_loss",
    "ppo_update",
    "train_ppo",
]


@dataclass
class PPOConfig:
    """PPO hyper-parameters (CleanRL defaults; gamma and Adam as in the paper).

    ``num_envs`` is used by :func:`make_vec_env`; :func:`train_ppo` uses ``envs.num_envs``.
    Batch size = num_envs * num_steps (1024); minibatches of ``minibatch_size`` (4 per epoch).
    ``torch_threads`` sets ``torch.set_num_threads`` during the update phase and
    ``torch_threads_act`` during acting (None: leave unchanged); both are restored afterwards.
    """

    num_envs: int = 8
    num_steps: int = 128
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_coef: float = 0.2
    clip_vloss: bool = False  # clip the value loss around the old values (CleanRL default True)
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    update_epochs: int = 4
    minibatch_size: int = 256
    learning_rate: float = 2.5e-4
    anneal_lr: bool = True
    adam_eps: float = 1e-8  # paper: Adam defaults (CleanRL uses 1e-5)
    max_grad_norm: float = 0.5
    norm_adv: bool = True
    target_kl: float | None = None
    seed: int | None = 0
    torch_threads: int | None = None
    torch_threads_act: int | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict form (safe inside ``torch.save`` checkpoints)."""
        return asdict(self)


class _Threads:
    """Context manager: ``torch.set_num_threads(n)`` inside, previous value restored outside."""

    def __init__(self, n: int | None) -> None:
        self.n, self.prev = n, None

    def __enter__(self) -> None:
        if self.n is not None:
            self.prev = torch.get_num_threads()
            if self.prev != self.n:
                torch.set_num_threads(self.n)

    def __exit__(self, *exc: object) -> None:
        if self.prev is not None and self.prev != self.n:
            torch.set_num_threads(self.prev)


def ppo_update(
    net: nn.Module,
    optimizer: torch.optim.Optimizer,
    buf: RolloutBuffer,
    config: PPOConfig,
    generator: torch.Generator | None = None,
) -> dict[str, float]:
    """``update_epochs`` passes of minibatch PPO over a filled ``buf`` (after :func:`collect_rollout`).

    Transitions with ``valid == 0`` are masked out of the loss and of the advantage normalisation.
    Returns the mean over minibatches of :func:`ppo_loss`'s stats plus ``explained_variance``.
    Runs on ``buf.device`` (the net's; `generator` must be on it too): the stats are read back to
    the host once per epoch, not once per minibatch.
    """
    cfg = config
    batch = buf.num_steps * buf.num_envs
    mb_size = min(cfg.minibatch_size, batch)
    b_obs = buf.flat_obs()
    b_actions = buf.actions.reshape(batch, *buf.actions.shape[2:])
    b_logprobs, b_values = buf.logprobs.reshape(-1), buf.values.reshape(-1)
    b_adv, b_ret, b_valid = buf.advantages.reshape(-1), buf.returns.reshape(-1), buf.valid.reshape(-1)
    use_mask = bool((b_valid < 1).any())
    sums: dict[str, float] = {}
    n_mb = 0
    for _epoch in range(cfg.update_epochs):
        perm = torch.randperm(batch, generator=generator, device=buf.device)
        epoch_stats: list[dict[str, torch.Tensor]] = []
        for start in range(0, batch, mb_size):
            mb = perm[start : start + mb_size]
            mask = b_valid[mb] if use_mask else None
            _, new_logprob, entropy, new_value = net.get_action_and_value(
                RolloutBuffer.index_obs(b_obs, mb), b_actions[mb]
            )
            adv = b_adv[mb]
            if cfg.norm_adv and adv.numel() > 1:
                mu = masked_mean(adv, mask)
                adv = (adv - mu) / (masked_mean((adv - mu) ** 2, mask).sqrt() + 1e-8)
            loss, st = ppo_loss(
                new_logprob,
                b_logprobs[mb],
                adv,
                new_value,
                b_ret[mb],
                entropy,
                cfg.clip_coef,
                cfg.vf_coef,
                cfg.ent_coef,
                old_values=b_values[mb] if cfg.clip_vloss else None,
                mask=mask,
            )
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if cfg.max_grad_norm is not None and cfg.max_grad_norm > 0:
                nn.utils.clip_grad_norm_(net.parameters(), cfg.max_grad_norm)
            optimizer.step()
            epoch_stats.append(st)
        keys = list(epoch_stats[0])
        table = torch.stack([torch.stack([st[k].float() for k in keys]) for st in epoch_stats]).tolist()
        for row in table:  # the same float sums, in the same order, as adding each minibatch's
            for k, v in zip(keys, row, strict=True):
                sums[k] = sums.get(k, 0.0) + v
            n_mb += 1
        kls = [row[keys.index("approx_kl")] for row in table]
        if cfg.target_kl is not None and float(np.mean(kls)) > cfg.target_kl:
            break
    with torch.no_grad():
        vmask = b_valid > 0
        y_true, y_pred = b_ret[vmask], b_values[vmask]
        var_y = float(y_true.var()) if y_true.numel() > 1 else 0.0
        ev = math.nan if var_y == 0 else 1.0 - float((y_true - y_pred).var()) / var_y
    return {**{k: v / max(n_mb, 1) for k, v in sums.items()}, "explained_variance": ev}


def train_ppo(
    envs: gym.vector.VectorEnv,
    net: nn.Module,
    config: PPOConfig | None = None,
    total_steps: int = 100_000,
    callback: Callable[[dict[str, Any]], bool | None] | None = None,
    optimizer: torch.optim.Optimizer | None = None,
) -> dict[str, Any]:
    """Train ``net`` with PPO on ``envs`` for about ``total_steps`` environment steps (all envs counted).

    Args:
        envs: gymnasium vector env with ``Box`` actions and ``Box`` or ``Dict`` observations; SAME_STEP
            autoreset preferred (see module docstring), NEXT_STEP supported.
        net: actor-critic with ``get_value`` and ``get_action_and_value`` (e.g. ``WorkerNet``,
            ``MLPActorCritic``). Trained in place on its own device.
        config: :class:`PPOConfig`.
        total_steps: environment steps; rounded down to whole rollouts of ``num_envs * num_steps``
            (at least one).
        callback: called after every update with that update's stats dict (see below); returning
            ``False`` stops training.
        optimizer: continue with an existing optimizer (else Adam on ``net.parameters()``).

    Returns:
        dict with ``global_step``, ``time_s``, ``steps_per_second``, ``episode_returns``,
        ``episode_lengths``, ``episode_end_steps`` (global step at which each episode ended),
        ``episode_success`` (0/1 per episode whose env reported ``info["is_success"]``; else empty),
        ``updates`` (list of per-update dicts: ``update``, ``global_step``, ``learning_rate``,
        ``pg_loss``, ``v_loss``, ``entropy``, ``approx_kl``, ``clipfrac``, ``explained_variance``,
        ``steps_per_second``, ``episodes`` and ``mean_return`` of the episodes finished in that
        rollout (NaN if none), ``success_rate`` likewise), and ``optimizer`` (for continuing).
    """
    cfg = config or PPOConfig()
    if not isinstance(envs.single_action_space, gym.spaces.Box):
        raise TypeError("train_ppo supports Box (continuous) action spaces only")
    autoreset_mode(envs)
    device = next(net.parameters()).device
    batch = envs.num_envs * cfg.num_steps
    num_updates = max(1, total_steps // batch)

    gen = seeded_generator(cfg.seed, device)
    opt = optimizer or torch.optim.Adam(net.parameters(), lr=cfg.learning_rate, eps=cfg.adam_eps)
    buf = RolloutBuffer(
        cfg.num_steps, envs.num_envs, envs.single_observation_space, tuple(envs.single_action_space.shape), device
    )
    carry = RolloutCarry.start(envs, cfg.seed)
    eps = carry.episodes
    updates: list[dict[str, Any]] = []
    t_start = time.perf_counter()

    for update in range(1, num_updates + 1):
        if cfg.anneal_lr:
            for g in opt.param_groups:
                g["lr"] = cfg.learning_rate * (1.0 - (update - 1.0) / num_updates)
        n_before, s_before = len(eps["returns"]), len(eps["success"])
        net.eval()
        with _Threads(cfg.torch_threads_act):
            collect_rollout(envs, net, buf, carry, cfg.gamma, cfg.gae_lambda, gen)
        net.train()
        with _Threads(cfg.torch_threads):
            st = ppo_update(net, opt, buf, cfg, gen)
        new_ret, new_succ = eps["returns"][n_before:], eps["success"][s_before:]
        ustats: dict[str, Any] = {
            "update": update,
            "global_step": carry.global_step,
            "learning_rate": float(opt.param_groups[0]["lr"]),
            **st,
            "steps_per_second": carry.global_step / max(time.perf_counter() - t_start, 1e-9),
            "episodes": len(new_ret),
            "mean_return": float(np.mean(new_ret)) if new_ret else math.nan,
            "success_rate": float(np.mean(new_succ)) if new_succ else math.nan,
        }
        updates.append(ustats)
        if callback is not None and callback(ustats) is False:
            break

    elapsed = time.perf_counter() - t_start
    return {
        "global_step": carry.global_step,
        "time_s": elapsed,
        "steps_per_second": carry.global_step / max(elapsed, 1e-9),
        "episode_returns": eps["returns"],
        "episode_lengths": eps["lengths"],
        "episode_end_steps": eps["end_steps"],
        "episode_success": eps["success"],
        "updates": updates,
        "optimizer": opt,
    }


def evaluate_policy(
    env: gym.Env,
    net: nn.Module,
    episodes: int = 10,
    seed: int = 0,
    deterministic: bool = True,
) -> dict[str, Any]:
    """Run ``episodes`` episodes of a single (non-vector) env with ``net``'s mean action (or samples).

    Returns ``returns``, ``lengths``, ``success`` (list of 0/1 from ``info["is_success"]``, if any)
    and ``mean_return``.
    """
    device = next(net.parameters()).device
    space = env.action_space
    gen = torch.Generator(device=device).manual_seed(seed)
    rets, lens, succ = [], [], []
    net.eval()
    for ep in range(episodes):
        obs, info = env.reset(seed=seed + ep)
        done, ret, n = False, 0.0, 0
        while not done:
            ob = obs_to_tensor(obs, device)
            ob = {k: v.unsqueeze(0) for k, v in ob.items()} if isinstance(ob, dict) else ob.unsqueeze(0)
            with torch.no_grad():
                a, *_ = net.get_action_and_value(ob, deterministic=deterministic, generator=gen)
            act = np.clip(a[0].cpu().numpy(), space.low, space.high)  # type: ignore[attr-defined]
            obs, r, term, trunc, info = env.step(act)
            ret, n, done = ret + float(r), n + 1, bool(term or trunc)
        rets.append(ret)
        lens.append(n)
        if "is_success" in info:
            succ.append(float(bool(info["is_success"])))
    return {"returns": rets, "lengths": lens, "success": succ, "mean_return": float(np.mean(rets))}
