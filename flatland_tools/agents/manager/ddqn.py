"""Double DQN for the manager (paper sec. 3.3, 4 and Algorithm 2), with an SMDP discount.

The manager acts once per macro-step. A macro-step that took ``k`` primitive steps is discounted by
``gamma ** k`` when ``DDQNConfig.smdp_discount`` is on (Sutton, Precup & Singh's SMDP Q-learning);
with it off every macro-step counts as one step (the paper's Algorithm 2 is plain DDQN over
macro-steps). Note the scale: with gamma 0.99 and macro-steps of 20-260 primitive steps (paper
Table 2), ``gamma ** k`` is 0.82 .. 0.07, so a goal reward four macro-steps ahead is worth almost
nothing at the start; use a higher gamma (e.g. 0.999) with the SMDP discount, or turn it off.

Pieces: :class:`DDQNConfig`, the pure :func:`ddqn_target`, :func:`linear_schedule`,
:class:`DDQNAgent` (``act`` / ``observe`` / ``update`` / ``state_dict``) and a plain single-env loop
:func:`train_ddqn`.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F

from flatland_tools.agents.buffers import ReplayBuffer
from flatland_tools.agents.devices import resolve_device, to_cpu
from flatland_tools.agents.networks import QNet

__all__ = ["DDQNAgent", "DDQNConfig", "ddqn_target", "linear_schedule", "train_ddqn"]


@dataclass
class DDQNConfig:
    """Manager hyper-parameters (paper: Adam defaults, lr 1e-3, replay 1000, batch 4, sync every 100).

    ``target_sync_every`` counts gradient updates (the paper's loop does one update per iteration).
    Updates start once the buffer holds more than ``learning_starts`` transitions (paper: more than
    ``batch_size``). Epsilon decays linearly from ``eps_start`` to ``eps_end`` over
    ``eps_decay_steps`` calls to :meth:`DDQNAgent.observe`.
    """

    learning_rate: float = 1e-3
    adam_betas: tuple[float, float] = (0.9, 0.999)
    adam_eps: float = 1e-8
    buffer_size: int = 1000
    batch_size: int = 4
    learning_starts: int = 4
    train_freq: int = 1
    target_sync_every: int = 100
    gamma: float = 0.99
    smdp_discount: bool = True
    eps_start: float = 1.0
    eps_end: float = 0.05
    eps_decay_steps: int = 1000
    hidden: int = 128
    loss: str = "mse"  # "mse" (paper's compute_td_loss) or "huber"
    max_grad_norm: float | None = None
    seed: int | None = 0
    device: str = "cpu"  # auto, cpu, cuda or cuda:N; in a run, `HRLConfig.device` decides instead

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict form (safe inside ``torch.save`` checkpoints); tuples become lists."""
        d = asdict(self)
        d["adam_betas"] = list(d["adam_betas"])
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> DDQNConfig:
        """Inverse of :meth:`to_dict` (unknown keys ignored)."""
        names = {f.name for f in fields(cls)}
        kw = {k: v for k, v in d.items() if k in names}
        if "adam_betas" in kw:
            kw["adam_betas"] = tuple(kw["adam_betas"])
        return cls(**kw)


def linear_schedule(start: float, end: float, duration: int, t: int) -> float:
    """``start`` at ``t = 0``, linearly to ``end`` at ``t = duration``, then ``end``."""
    if duration <= 0:
        return end
    if t >= duration:
        return end
    frac = max(t / duration, 0.0)
    return start + frac * (end - start)


def ddqn_target(
    reward: torch.Tensor,
    next_q_online: torch.Tensor,
    next_q_target: torch.Tensor,
    done: torch.Tensor,
    gamma_k: torch.Tensor | float,
    next_mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """Double-DQN target ``r + gamma_k * (1 - done) * Q_target(s', argmax_a Q_online(s', a))``.

    Args:
        reward: ``(B,)`` reward of the (macro-)step.
        next_q_online: ``(B, A)`` online-network Q-values at the next state (selects the action).
        next_q_target: ``(B, A)`` target-network Q-values at the next state (evaluates it).
        done: ``(B,)`` 1 where the episode *terminated* (no bootstrap); truncation is not done.
        gamma_k: discount, scalar or ``(B,)``; ``gamma ** k`` for a macro-step of ``k`` primitive steps.
        next_mask: optional bool ``(B, A)``: the actions allowed at the next state (the argmax is
            taken over these only; a row with none allowed falls back to all actions).

    Returns:
        ``(B,)`` targets (no gradient flows through them).
    """
    with torch.no_grad():
        if next_mask is not None:
            allowed = next_mask.bool() | ~next_mask.bool().any(dim=1, keepdim=True)
            next_q_online = next_q_online.masked_fill(~allowed, float("-inf"))
        a_star = next_q_online.argmax(dim=1, keepdim=True)
        q_next = next_q_target.gather(1, a_star).squeeze(1)
        return reward.float() + torch.as_tensor(gamma_k, dtype=torch.float32) * (1.0 - done.float()) * q_next


class DDQNAgent:
    """Double DQN agent over a flat observation vector and ``n_actions`` discrete actions.

    ``act(obs)`` -> int; ``observe(obs, action, reward, next_obs, terminated, duration)`` stores a
    transition and (every ``train_freq`` calls) runs :meth:`update`; ``state_dict()`` gives a
    ``torch.load(weights_only=True)``-safe checkpoint. The networks and the replay buffer live on
    `device` (default: ``config.device`` resolved, see `agents.devices.resolve_device`).
    """

    def __init__(
        self,
        obs_dim: int,
        n_actions: int,
        config: DDQNConfig | None = None,
        device: torch.device | str | None = None,
    ) -> None:
        self.config = cfg = config or DDQNConfig()
        self.obs_dim, self.n_actions = int(obs_dim), int(n_actions)
        self.device = resolve_device(cfg.device, "ddqn.device") if device is None else torch.device(device)
        self.generator = torch.Generator()
        if cfg.seed is not None:
            self.generator.manual_seed(cfg.seed)
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(cfg.seed)
                self.q = QNet(self.obs_dim, self.n_actions, cfg.hidden)
        else:
            self.generator.seed()
            self.q = QNet(self.obs_dim, self.n_actions, cfg.hidden)
        self.q.to(self.device)
        self.q_target = copy.deepcopy(self.q)
        self.q_target.requires_grad_(False)
        self.optimizer = torch.optim.Adam(
            self.q.parameters(), lr=cfg.learning_rate, betas=tuple(cfg.adam_betas), eps=cfg.adam_eps
        )
        self.buffer = ReplayBuffer(cfg.buffer_size, self.obs_dim, self.device, n_actions=self.n_actions)
        self.num_steps = 0  # observe() calls
        self.num_updates = 0

    # ---- acting ----
    def epsilon(self, step: int | None = None) -> float:
        """Exploration rate at ``step`` (default: the current number of observed transitions)."""
        c = self.config
        return linear_schedule(c.eps_start, c.eps_end, c.eps_decay_steps, self.num_steps if step is None else step)

    def q_values(self, obs: Any) -> torch.Tensor:
        """Online Q-values ``(n_actions,)`` for one observation, or ``(B, n_actions)`` for a batch."""
        x = torch.as_tensor(np.asarray(obs), dtype=torch.float32, device=self.device)
        with torch.no_grad():
            return self.q(x.reshape(1, -1))[0] if x.dim() <= 1 else self.q(x)

    def act(self, obs: Any, epsilon: float | None = None, mask: Any = None) -> int:
        """Epsilon-greedy action for one observation ``(obs_dim,)``; ``epsilon=None`` uses the schedule.

        ``mask``: optional bool ``(n_actions,)`` of the allowed actions (both the random and the
        greedy choice keep to them).
        """
        eps = self.epsilon() if epsilon is None else float(epsilon)
        allowed = (
            torch.ones(self.n_actions, dtype=torch.bool) if mask is None else torch.as_tensor(np.asarray(mask, bool))
        )
        if allowed.shape != (self.n_actions,) or not bool(allowed.any()):
            raise ValueError(f"mask must be a bool array of shape ({self.n_actions},) with at least one True")
        if float(torch.rand((), generator=self.generator)) < eps:
            choices = torch.nonzero(allowed).squeeze(1)
            return int(choices[torch.randint(len(choices), (), generator=self.generator)])
        return int(self.q_values(obs).masked_fill(~allowed.to(self.device), float("-inf")).argmax())

    # ---- learning ----
    def observe(
        self,
        obs: Any,
        action: int,
        reward: float,
        next_obs: Any,
        done: bool,
        duration: int = 1,
        next_mask: Any = None,
    ) -> dict[str, float] | None:
        """Store a transition (``done`` = terminated; ``next_mask``: the actions allowed at
        ``next_obs``, None for all) and train every ``train_freq`` calls.

        Returns the update's stats, or None if no update ran.
        """
        self.buffer.add(obs, action, reward, next_obs, done, duration, next_mask)
        self.num_steps += 1
        if self.num_steps % max(self.config.train_freq, 1) == 0:
            return self.update()
        return None

    def update(self) -> dict[str, float] | None:
        """One gradient step on a replay minibatch (None until the buffer exceeds ``learning_starts``).

        Syncs the target network every ``target_sync_every`` updates. Stats: ``loss``, ``q_mean``.
        """
        c = self.config
        if len(self.buffer) <= max(c.learning_starts, 0) or len(self.buffer) == 0:
            return None
        b = self.buffer.sample(c.batch_size, self.generator)
        with torch.no_grad():
            gamma_k = c.gamma ** b["durations"].float() if c.smdp_discount else torch.full_like(b["rewards"], c.gamma)
            target = ddqn_target(
                b["rewards"], self.q(b["next_obs"]), self.q_target(b["next_obs"]), b["dones"], gamma_k, b["next_masks"]
            )
        q = self.q(b["obs"]).gather(1, b["actions"].unsqueeze(1)).squeeze(1)
        loss = F.smooth_l1_loss(q, target) if c.loss == "huber" else F.mse_loss(q, target)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if c.max_grad_norm:
            torch.nn.utils.clip_grad_norm_(self.q.parameters(), c.max_grad_norm)
        self.optimizer.step()
        self.num_updates += 1
        if self.num_updates % c.target_sync_every == 0:
            self.sync_target()
        return {"loss": float(loss.detach()), "q_mean": float(q.detach().mean())}

    def sync_target(self) -> None:
        """Copy the online network into the target network."""
        self.q_target.load_state_dict(self.q.state_dict())

    # ---- checkpoints ----
    def state_dict(self, include_replay: bool = True) -> dict[str, Any]:
        """Networks, optimizer, counters, RNG state, config (and the replay buffer): tensors (on the
        CPU, whatever the agent's device) and primitives."""
        d: dict[str, Any] = {
            "q": to_cpu(self.q.state_dict()),
            "q_target": to_cpu(self.q_target.state_dict()),
            "optimizer": to_cpu(self.optimizer.state_dict()),
            "num_steps": self.num_steps,
            "num_updates": self.num_updates,
            "rng": self.generator.get_state(),
            "config": self.config.to_dict(),
            "obs_dim": self.obs_dim,
            "n_actions": self.n_actions,
        }
        if include_replay:
            d["replay"] = self.buffer.state_dict()
        return d

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore from :meth:`state_dict` (shapes must match)."""
        self.q.load_state_dict(state["q"])
        self.q_target.load_state_dict(state["q_target"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.num_steps = int(state["num_steps"])
        self.num_updates = int(state["num_updates"])
        self.generator.set_state(state["rng"])
        if "replay" in state:
            self.buffer.load_state_dict(state["replay"])


def train_ddqn(
    env: gym.Env,
    agent: DDQNAgent,
    total_steps: int,
    callback: Callable[[dict[str, Any]], bool | None] | None = None,
    duration_key: str = "duration",
    seed: int | None = 0,
) -> dict[str, Any]:
    """Algorithm 2 as a plain loop over a single (non-vector) env with a flat ``Box`` obs and Discrete actions.

    ``info[duration_key]`` (primitive steps of the macro-step) feeds the SMDP discount; 1 if absent.
    ``callback`` gets a dict per finished episode (``episode``, ``step``, ``return``, ``length``,
    ``epsilon``, ``is_success`` if reported); returning False stops. Returns lists ``episode_returns``,
    ``episode_lengths``, ``episode_success``, ``losses`` and ``num_steps``.
    """
    out: dict[str, Any] = {"episode_returns": [], "episode_lengths": [], "episode_success": [], "losses": []}
    obs, _ = env.reset(seed=seed)
    ep_ret, ep_len = 0.0, 0
    for step in range(total_steps):
        action = agent.act(obs)
        next_obs, reward, term, trunc, info = env.step(action)
        st = agent.observe(obs, action, float(reward), next_obs, bool(term), int(info.get(duration_key, 1)))
        if st is not None:
            out["losses"].append(st["loss"])
        ep_ret += float(reward)
        ep_len += 1
        obs = next_obs
        if term or trunc:
            out["episode_returns"].append(ep_ret)
            out["episode_lengths"].append(ep_len)
            rec: dict[str, Any] = {
                "episode": len(out["episode_returns"]),
                "step": step + 1,
                "return": ep_ret,
                "length": ep_len,
                "epsilon": agent.epsilon(),
            }
            if "is_success" in info:
                out["episode_success"].append(float(bool(info["is_success"])))
                rec["is_success"] = bool(info["is_success"])
            obs, _ = env.reset()
            ep_ret, ep_len = 0.0, 0
            if callback is not None and callback(rec) is False:
                break
    out["num_steps"] = agent.num_steps
    return out
