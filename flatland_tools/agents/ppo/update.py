"""PPO's pure functions, checked by hand in ``tests/agents/test_ppo.py``: GAE (bootstrapping on
truncation, not termination), a masked mean, and the clipped-surrogate loss."""

from __future__ import annotations

import torch

__all__ = ["compute_gae", "masked_mean", "ppo_loss"]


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
