"""PPO for the workers (continuous Gaussian actions), CleanRL-style, with pure update functions.

* :func:`compute_gae` -- generalised advantage estimation that bootstraps on truncation, not on
  termination.
* :func:`ppo_loss` -- clipped surrogate + value loss - entropy bonus.
* :func:`train_ppo` -- one plain training loop over a gymnasium vector env (``Box`` or ``Dict``
  observations, ``Box`` actions), with an actor-critic from :mod:`flatland_tools.agents.networks`.

Autoreset and truncation (gymnasium 1.x vector envs)
----------------------------------------------------
Create vector envs with ``autoreset_mode=gymnasium.vector.AutoresetMode.SAME_STEP`` (see
:func:`make_vec_env`). Then a step that ends an episode already returns the *reset* observation,
and ``infos["final_obs"][i]`` holds the last observation of the finished episode. The loop
evaluates ``V(final_obs)`` for truncated (not terminated) envs and stores it in
``RolloutBuffer.final_values``; :func:`compute_gae` bootstraps from it. No step is wasted.

The gymnasium default, ``NEXT_STEP``, is also handled: there the step *after* an episode end ignores
its action, resets, and returns reward 0. The observation stored for that step is the final
observation, so its value (already computed while acting) is exactly the bootstrap value of the
truncated step before it; the reset step itself is marked ``valid = 0`` and masked out of the loss,
the advantage normalisation and the episode statistics. ``DISABLED`` mode is refused.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from torch import nn

from flatland_tools.agents.buffers import RolloutBuffer, obs_to_tensor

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


def make_vec_env(
    env_fn: Callable[[], gym.Env],
    num_envs: int,
    asynchronous: bool = False,
    autoreset_mode: AutoresetMode = AutoresetMode.SAME_STEP,
) -> gym.vector.VectorEnv:
    """A ``SyncVectorEnv`` (or ``AsyncVectorEnv``) of ``num_envs`` copies, SAME_STEP autoreset by default."""
    fns = [env_fn for _ in range(num_envs)]
    cls = gym.vector.AsyncVectorEnv if asynchronous else gym.vector.SyncVectorEnv
    return cls(fns, autoreset_mode=autoreset_mode)


def compute_gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    terminations: torch.Tensor,
    truncations: torch.Tensor,
    next_value: torch.Tensor,
    gamma: float,
    lam: float,
    final_values: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimation with termination/truncation handled separately.

    Args:
        rewards, values, terminations, truncations: ``(T, N)`` (0/1 floats or bools for the flags);
            ``values[t] = V(obs_t)``.
        next_value: ``(N,)``, ``V`` of the observation after the last step.
        gamma, lam: discount and GAE lambda.
        final_values: ``(T, N)`` or None. Bootstrap value of the *final* observation where step t ended
            an episode by truncation (SAME_STEP autoreset, where ``obs_{t+1}`` is already the reset
            observation). If None, the observation that followed step t is taken to be
            ``values[t+1]`` (``next_value`` for the last step), which is right for NEXT_STEP autoreset.

    For each step::

        v_next_t = final_values[t] if (final_values given and truncated_t) else values[t+1]
        delta_t  = r_t + gamma * v_next_t * (1 - terminated_t) - values[t]
        A_t      = delta_t + gamma * lam * (1 - (terminated_t or truncated_t)) * A_{t+1}

    Returns:
        ``advantages (T, N)`` and ``returns = advantages + values (T, N)``.
    """
    values = values.float()
    term = terminations.float()
    trunc = truncations.float()
    done = torch.clamp(term + trunc, max=1.0)
    next_values = torch.cat([values[1:], next_value.float().reshape(1, -1)], dim=0)
    if final_values is not None:
        next_values = torch.where(trunc > 0, final_values.float(), next_values)
    deltas = rewards.float() + gamma * next_values * (1.0 - term) - values
    advantages = torch.zeros_like(values)
    last = torch.zeros_like(values[0])
    for t in reversed(range(values.shape[0])):
        last = deltas[t] + gamma * lam * (1.0 - done[t]) * last
        advantages[t] = last
    return advantages, advantages + values


def masked_mean(x: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Mean of ``x`` over entries where ``mask`` is 1 (plain mean if ``mask`` is None)."""
    if mask is None:
        return x.mean()
    return (x * mask).sum() / mask.sum().clamp(min=1.0)


def ppo_loss(
    new_logprob: torch.Tensor,
    old_logprob: torch.Tensor,
    advantages: torch.Tensor,
    values: torch.Tensor,
    returns: torch.Tensor,
    entropy: torch.Tensor,
    clip: float,
    vf_coef: float,
    ent_coef: float,
    old_values: torch.Tensor | None = None,
    mask: torch.Tensor | None = None,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The PPO objective on a minibatch (all inputs ``(B,)``).

    ``ratio = exp(new_logprob - old_logprob)``::

        pg_loss = mean(max(-A * ratio, -A * clamp(ratio, 1 - clip, 1 + clip)))
        v_loss  = 0.5 * mean((values - returns)^2)     (clipped around old_values if given)
        loss    = pg_loss - ent_coef * mean(entropy) + vf_coef * v_loss

    ``advantages`` are used as given (normalise before calling). ``mask`` (0/1) drops entries from
    every mean. Returns the scalar loss and detached stats: ``pg_loss``, ``v_loss``, ``entropy``,
    ``approx_kl`` (the ``(ratio - 1) - log ratio`` estimator) and ``clipfrac``.
    """
    logratio = new_logprob - old_logprob
    ratio = logratio.exp()
    pg1 = -advantages * ratio
    pg2 = -advantages * torch.clamp(ratio, 1.0 - clip, 1.0 + clip)
    pg_loss = masked_mean(torch.max(pg1, pg2), mask)
    if old_values is None:
        v_loss = 0.5 * masked_mean((values - returns) ** 2, mask)
    else:
        v_clipped = old_values + torch.clamp(values - old_values, -clip, clip)
        v_loss = 0.5 * masked_mean(torch.max((values - returns) ** 2, (v_clipped - returns) ** 2), mask)
    ent = masked_mean(entropy, mask)
    loss = pg_loss - ent_coef * ent + vf_coef * v_loss
    with torch.no_grad():
        stats = {
            "pg_loss": pg_loss.detach(),
            "v_loss": v_loss.detach(),
            "entropy": ent.detach(),
            "approx_kl": masked_mean((ratio - 1.0) - logratio, mask),
            "clipfrac": masked_mean(((ratio - 1.0).abs() > clip).float(), mask),
        }
    return loss, stats


def autoreset_mode(envs: gym.vector.VectorEnv) -> AutoresetMode:
    """The vector env's autoreset mode (gymnasium's default NEXT_STEP if unset); DISABLED is refused."""
    mode = envs.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
    mode = mode if isinstance(mode, AutoresetMode) else AutoresetMode(mode)
    if mode == AutoresetMode.DISABLED:
        raise ValueError("PPO needs an autoresetting vector env (SAME_STEP or NEXT_STEP), got DISABLED")
    return mode


def _stack_final_obs(final_obs: np.ndarray, idx: np.ndarray) -> Any:
    items = [final_obs[i] for i in idx]
    if isinstance(items[0], Mapping):
        return {k: np.stack([np.asarray(o[k]) for o in items]) for k in items[0]}
    return np.stack([np.asarray(o) for o in items])


def _success_flags(infos: Mapping[str, Any], mode: AutoresetMode, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(has_flag (N,), is_success (N,))`` of episodes that ended this step."""
    src = infos.get("final_info", {}) if mode == AutoresetMode.SAME_STEP else infos
    if "is_success" not in src:
        return np.zeros(n, bool), np.zeros(n, bool)
    has = np.asarray(src.get("_is_success", np.ones(n, bool)), dtype=bool)
    return has, np.asarray(src["is_success"], dtype=bool)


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


@dataclass
class RolloutCarry:
    """What one rollout hands to the next: the current observation, NEXT_STEP reset flags, episode tallies.

    ``episodes`` collects finished episodes: lists ``returns``, ``lengths``, ``end_steps``, ``success``.
    """

    next_obs: Any
    prev_done: np.ndarray
    ep_return: np.ndarray
    ep_length: np.ndarray
    global_step: int = 0
    episodes: dict[str, list] = field(
        default_factory=lambda: {"returns": [], "lengths": [], "end_steps": [], "success": []}
    )

    @classmethod
    def start(cls, envs: gym.vector.VectorEnv, seed: int | None = None) -> RolloutCarry:
        """Reset ``envs`` (with ``seed``) and start counting."""
        obs, _ = envs.reset(seed=seed)
        n = envs.num_envs
        return cls(obs, np.zeros(n, bool), np.zeros(n, np.float64), np.zeros(n, np.int64))


def collect_rollout(
    envs: gym.vector.VectorEnv,
    net: nn.Module,
    buf: RolloutBuffer,
    carry: RolloutCarry,
    gamma: float,
    gae_lambda: float,
    generator: torch.Generator | None = None,
) -> RolloutCarry:
    """Fill ``buf`` with ``buf.num_steps`` vector steps of ``net``'s policy, then its advantages and returns.

    Sets every field of :class:`RolloutBuffer` including ``advantages`` and ``returns`` (``(T, N)``).
    SAME_STEP: ``final_values[t, i] = V(infos["final_obs"][i])`` where env i truncated (and did not
    terminate) at step t. NEXT_STEP: ``valid[t, i] = 0`` for the reset step after an episode end.
    Actions sent to the env are clipped to the action space; the unclipped sample is stored.
    Finished episodes are appended to ``carry.episodes``. Returns the updated ``carry``.
    """
    mode = autoreset_mode(envs)
    device = buf.device
    space = envs.single_action_space
    low, high = space.low, space.high  # type: ignore[attr-defined]
    n_envs = envs.num_envs
    eps = carry.episodes
    next_obs = carry.next_obs
    buf.final_values.zero_()
    with torch.no_grad():
        for t in range(buf.num_steps):
            carry.global_step += n_envs
            buf.set_obs(t, next_obs)
            valid = ~carry.prev_done if mode == AutoresetMode.NEXT_STEP else np.ones(n_envs, dtype=bool)
            buf.valid[t] = torch.as_tensor(valid, dtype=torch.float32)
            action, logprob, _, value = net.get_action_and_value(obs_to_tensor(next_obs, device), generator=generator)
            buf.actions[t], buf.logprobs[t], buf.values[t] = action, logprob, value
            next_obs, reward, term, trunc, infos = envs.step(np.clip(action.cpu().numpy(), low, high))
            term, trunc = np.asarray(term, bool), np.asarray(trunc, bool)
            buf.rewards[t] = torch.as_tensor(np.asarray(reward, np.float32))
            buf.terminations[t] = torch.as_tensor(term, dtype=torch.float32)
            buf.truncations[t] = torch.as_tensor(trunc, dtype=torch.float32)

            if mode == AutoresetMode.SAME_STEP:
                boot = np.flatnonzero(trunc & ~term)
                if boot.size:
                    final = obs_to_tensor(_stack_final_obs(infos["final_obs"], boot), device)
                    buf.final_values[t, torch.as_tensor(boot, device=device)] = net.get_value(final).float()

            # episode bookkeeping (the reset steps of NEXT_STEP are not part of any episode)
            carry.ep_return += np.where(valid, reward, 0.0)
            carry.ep_length += valid
            done = (term | trunc) & valid
            if done.any():
                has_s, succ = _success_flags(infos, mode, n_envs)
                for i in np.flatnonzero(done):
                    eps["returns"].append(float(carry.ep_return[i]))
                    eps["lengths"].append(int(carry.ep_length[i]))
                    eps["end_steps"].append(carry.global_step)
                    if has_s[i]:
                        eps["success"].append(float(succ[i]))
                carry.ep_return[done] = 0.0
                carry.ep_length[done] = 0
            carry.prev_done = term | trunc

        next_value = net.get_value(obs_to_tensor(next_obs, device)).float()
        advantages, returns = compute_gae(
            buf.rewards,
            buf.values,
            buf.terminations,
            buf.truncations,
            next_value,
            gamma,
            gae_lambda,
            buf.final_values if mode == AutoresetMode.SAME_STEP else None,
        )
        buf.advantages.copy_(advantages)  # in place: the buffer may live in shared memory
        buf.returns.copy_(returns)
    carry.next_obs = next_obs
    return carry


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
        kls = []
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
            for k, v in st.items():
                sums[k] = sums.get(k, 0.0) + float(v)
            kls.append(float(st["approx_kl"]))
            n_mb += 1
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

    gen = torch.Generator(device=device)
    if cfg.seed is not None:
        gen.manual_seed(cfg.seed)
    else:
        gen.seed()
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
