"""PPO: GAE and loss by hand, autoreset handling, Dict observations, learning on a toy task."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from torch import nn

from flatland_tools.agents.buffers import RolloutBuffer
from flatland_tools.agents.networks import MLPActorCritic, WorkerNet
from flatland_tools.agents.ppo.train import (
    PPOConfig,
    RolloutCarry,
    collect_rollout,
    compute_gae,
    evaluate_policy,
    make_vec_env,
    ppo_loss,
    train_ppo,
)

# ---------------------------------------------------------------- toy envs


class PointEnv(gym.Env):
    """A point in [-2, 2]^d that must move to the origin.

    Reward: decrease in distance + 1 on success (distance < 0.1, terminates); truncated after 50 steps.
    """

    def __init__(self, dim: int = 2, max_steps: int = 50) -> None:
        self.dim, self.max_steps = dim, max_steps
        self.observation_space = spaces.Box(-2, 2, (dim,), np.float32)
        self.action_space = spaces.Box(-1, 1, (dim,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.x = self.np_random.uniform(-1, 1, self.dim).astype(np.float32)
        self.t = 0
        return self.x.copy(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        d0 = float(np.linalg.norm(self.x))
        self.x = np.clip(self.x + 0.1 * np.clip(action, -1, 1), -2, 2).astype(np.float32)
        self.t += 1
        d = float(np.linalg.norm(self.x))
        success = d < 0.1
        reward = d0 - d + (1.0 if success else 0.0)
        return self.x.copy(), reward, success, self.t >= self.max_steps, {"is_success": success}


class CounterEnv(gym.Env):
    """obs = [t / 10]; reward t + 1 at step t; truncated (or terminated) after 3 steps."""

    def __init__(self, terminate: bool = False) -> None:
        self.terminate = terminate
        self.observation_space = spaces.Box(0, 1, (1,), np.float32)
        self.action_space = spaces.Box(-1, 1, (1,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.t = 0
        return np.array([0.0], np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        reward = float(self.t + 1)
        self.t += 1
        end = self.t >= 3
        info = {"is_success": end and self.terminate}
        return np.array([self.t / 10], np.float32), reward, end and self.terminate, end and not self.terminate, info


class ValueIsObs(nn.Module):
    """Deterministic stand-in actor-critic: V(obs) = 1 + 10 * obs[0], action = 0 (log-prob 0)."""

    def __init__(self) -> None:
        super().__init__()
        self.dummy = nn.Parameter(torch.zeros(1))

    def get_value(self, obs: torch.Tensor) -> torch.Tensor:
        return 1.0 + 10.0 * obs[:, 0]

    def get_action_and_value(self, obs: torch.Tensor, action: Any = None, **_: Any) -> tuple[torch.Tensor, ...]:
        b = obs.shape[0]
        a = torch.zeros(b, 1) if action is None else action
        return a, torch.zeros(b), torch.zeros(b), self.get_value(obs)


class ImageEnv(gym.Env):
    """Dict obs like the workers' (stacked uint8 frames + proprio); reward for pushing action[0] up."""

    def __init__(self, proprio: bool = True) -> None:
        sp = {"image": spaces.Box(0, 255, (4, 84, 84, 3), np.uint8)}
        if proprio:
            sp["proprio"] = spaces.Box(-np.inf, np.inf, (12,), np.float32)
        self.observation_space = spaces.Dict(sp)
        self.action_space = spaces.Box(-1, 1, (6,), np.float32)
        self.proprio = proprio

    def _obs(self) -> dict[str, np.ndarray]:
        o = {"image": self.np_random.integers(0, 256, (4, 84, 84, 3), dtype=np.uint8)}
        if self.proprio:
            o["proprio"] = self.np_random.standard_normal(12).astype(np.float32)
        return o

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        self.t += 1
        return self._obs(), float(action[0]), False, self.t >= 5, {"is_success": bool(action[0] > 0)}


# ---------------------------------------------------------------- GAE


def test_gae_termination_by_hand() -> None:
    # gamma 0.9, lambda 0.8; episode terminates at t=1
    r = torch.tensor([[1.0], [2.0], [3.0]])
    v = torch.tensor([[0.5], [1.0], [1.5]])
    term = torch.tensor([[0.0], [1.0], [0.0]])
    trunc = torch.zeros(3, 1)
    adv, ret = compute_gae(r, v, term, trunc, torch.tensor([2.0]), 0.9, 0.8)
    # t=2: 3 + 0.9*2.0 - 1.5 = 3.3
    # t=1: 2 - 1.0 = 1.0 (no bootstrap, chain cut)
    # t=0: delta 1 + 0.9*1.0 - 0.5 = 1.4 ; A = 1.4 + 0.9*0.8*1.0 = 2.12
    assert torch.allclose(adv[:, 0], torch.tensor([2.12, 1.0, 3.3]))
    assert torch.allclose(ret[:, 0], torch.tensor([2.62, 2.0, 4.8]))


def test_gae_truncation_bootstraps_from_final_value_by_hand() -> None:
    r = torch.tensor([[1.0], [2.0], [3.0]])
    v = torch.tensor([[0.5], [1.0], [1.5]])
    term = torch.zeros(3, 1)
    trunc = torch.tensor([[0.0], [1.0], [0.0]])
    final = torch.tensor([[99.0], [4.0], [99.0]])  # only used where truncated
    adv, _ = compute_gae(r, v, term, trunc, torch.tensor([2.0]), 0.9, 0.8, final_values=final)
    # t=2: 3.3 ; t=1: 2 + 0.9*4.0 - 1.0 = 4.6 (chain cut) ; t=0: 1.4 + 0.72*4.6 = 4.712
    assert torch.allclose(adv[:, 0], torch.tensor([4.712, 4.6, 3.3]))
    # without final_values (NEXT_STEP convention) the value of the next stored obs is used: 1.5
    adv2, _ = compute_gae(r, v, term, trunc, torch.tensor([2.0]), 0.9, 0.8)
    # t=1: 2 + 0.9*1.5 - 1.0 = 2.35 ; t=0: 1.4 + 0.72*2.35 = 3.092
    assert torch.allclose(adv2[:, 0], torch.tensor([3.092, 2.35, 3.3]))


def test_gae_termination_wins_over_truncation_and_batches_envs() -> None:
    r = torch.tensor([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    v = torch.tensor([[0.5, 0.5], [1.0, 1.0], [1.5, 1.5]])
    term = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
    trunc = torch.tensor([[0.0, 0.0], [1.0, 1.0], [0.0, 0.0]])  # env 0: both flags at t=1
    final = torch.tensor([[0.0, 0.0], [4.0, 4.0], [0.0, 0.0]])
    adv, _ = compute_gae(r, v, term.bool(), trunc.bool(), torch.tensor([2.0, 2.0]), 0.9, 0.8, final)
    assert torch.allclose(adv[:, 0], torch.tensor([2.12, 1.0, 3.3]))  # as terminated
    assert torch.allclose(adv[:, 1], torch.tensor([4.712, 4.6, 3.3]))  # as truncated


def test_gae_lambda_one_is_discounted_return() -> None:
    r = torch.tensor([[1.0], [1.0], [1.0]])
    v = torch.zeros(3, 1)
    _, ret = compute_gae(r, v, torch.zeros(3, 1), torch.zeros(3, 1), torch.tensor([10.0]), 0.5, 1.0)
    assert torch.allclose(ret[:, 0], torch.tensor([1 + 0.5 + 0.25 + 1.25, 1 + 0.5 + 2.5, 1 + 5.0]))


# ---------------------------------------------------------------- loss


def _loss_inputs() -> dict[str, torch.Tensor]:
    ratio = torch.tensor([1.5, 0.5, 1.1, 0.7, 1.5])
    old = torch.tensor([-1.0, -2.0, -0.5, -1.5, -3.0])
    return {
        "new_logprob": (old + ratio.log()).requires_grad_(),
        "old_logprob": old,
        "advantages": torch.tensor([1.0, -1.0, 2.0, 1.0, -1.0]),
        "values": torch.tensor([1.0, 2.0, 3.0, 4.0, 5.0]),
        "returns": torch.tensor([1.5, 2.0, 2.0, 4.0, 6.0]),
        "entropy": torch.tensor([1.0, 1.0, 1.0, 1.0, 2.0]),
    }


def test_ppo_loss_by_hand() -> None:
    x = _loss_inputs()
    loss, st = ppo_loss(**x, clip=0.2, vf_coef=0.5, ent_coef=0.01)
    # per sample max(-A r, -A clip(r)):
    #  r=1.5 A=+1: max(-1.5, -1.2) = -1.2  (clipped above)
    #  r=0.5 A=-1: max( 0.5,  0.8) =  0.8  (clipped below)
    #  r=1.1 A=+2: -2.2 (inside the band)
    #  r=0.7 A=+1: max(-0.7, -0.8) = -0.7  (unclipped: pessimistic side)
    #  r=1.5 A=-1: max( 1.5,  1.2) =  1.5  (unclipped: pessimistic side)
    assert st["pg_loss"].item() == pytest.approx(-1.8 / 5)
    assert st["v_loss"].item() == pytest.approx(0.5 * (0.25 + 0 + 1 + 0 + 1) / 5)
    assert st["entropy"].item() == pytest.approx(1.2)
    assert loss.item() == pytest.approx(-0.36 - 0.01 * 1.2 + 0.5 * 0.225)
    assert st["clipfrac"].item() == pytest.approx(0.8)
    approx_kl = np.mean([(r - 1) - math.log(r) for r in (1.5, 0.5, 1.1, 0.7, 1.5)])
    assert st["approx_kl"].item() == pytest.approx(approx_kl, rel=1e-5)
    loss.backward()
    # clipped samples give no gradient; others d/dlogp = -A r / B
    expected = torch.tensor([0.0, 0.0, -2 * 1.1 / 5, -0.7 / 5, 1.5 / 5])
    assert torch.allclose(x["new_logprob"].grad, expected, atol=1e-6)


def test_ppo_loss_mask_and_value_clipping() -> None:
    x = _loss_inputs()
    mask = torch.tensor([1.0, 1.0, 1.0, 1.0, 0.0])
    _, st = ppo_loss(**x, clip=0.2, vf_coef=0.5, ent_coef=0.0, mask=mask)
    assert st["pg_loss"].item() == pytest.approx((-1.2 + 0.8 - 2.2 - 0.7) / 4)
    # value clipping: old values 0 -> clipped predictions clamp(v, -0.2, 0.2)
    x = _loss_inputs()
    _, st = ppo_loss(**x, clip=0.2, vf_coef=0.5, ent_coef=0.0, old_values=torch.zeros(5))
    vc = torch.full((5,), 0.2)
    ref = 0.5 * torch.max((x["values"] - x["returns"]) ** 2, (vc - x["returns"]) ** 2).mean()
    assert st["v_loss"].item() == pytest.approx(ref.item())


# ---------------------------------------------------------------- autoreset handling


def _rollout(mode: AutoresetMode, terminate: bool, steps: int = 8) -> tuple[RolloutBuffer, RolloutCarry]:
    envs = make_vec_env(lambda: CounterEnv(terminate), 1, autoreset_mode=mode)
    buf = RolloutBuffer(steps, 1, envs.single_observation_space, (1,))
    carry = RolloutCarry.start(envs, seed=0)
    collect_rollout(envs, ValueIsObs(), buf, carry, gamma=0.9, gae_lambda=0.8)
    envs.close()
    return buf, carry


@pytest.mark.parametrize("terminate", [False, True])
def test_same_step_and_next_step_give_the_same_advantages(terminate: bool) -> None:
    same, c_same = _rollout(AutoresetMode.SAME_STEP, terminate)
    nxt, c_next = _rollout(AutoresetMode.NEXT_STEP, terminate)
    # SAME_STEP: every step is real; NEXT_STEP: the step after each episode end is a reset step
    assert same.valid[:, 0].tolist() == [1.0] * 8
    assert nxt.valid[:, 0].tolist() == [1, 1, 1, 0, 1, 1, 1, 0]
    # the two complete episodes: SAME_STEP steps 0..5 == NEXT_STEP steps 0,1,2,4,5,6
    idx = [0, 1, 2, 4, 5, 6]
    assert torch.allclose(same.rewards[:6, 0], nxt.rewards[idx, 0])
    assert torch.allclose(same.advantages[:6, 0], nxt.advantages[idx, 0])
    assert torch.allclose(same.returns[:6, 0], nxt.returns[idx, 0])
    # hand check of one episode: rewards 1,2,3; V(obs_t) = 1 + t; final obs t=3 -> V = 4
    last = 3 + (0.0 if terminate else 0.9 * 4.0) - 3.0
    mid = 2 + 0.9 * 3 - 2
    first = 1 + 0.9 * 2 - 1
    a2, a1 = last, mid + 0.72 * last
    assert torch.allclose(same.advantages[:3, 0], torch.tensor([first + 0.72 * a1, a1, a2]))
    if not terminate:
        assert same.final_values[:, 0].tolist() == pytest.approx([0, 0, 4, 0, 0, 4, 0, 0])
    else:
        assert torch.all(same.final_values == 0)
    # episode statistics exclude the reset steps
    for c in (c_same, c_next):
        assert c.episodes["returns"] == [6.0, 6.0]
        assert c.episodes["lengths"] == [3, 3]
        assert c.episodes["success"] == [float(terminate)] * 2


def test_disabled_autoreset_is_refused() -> None:
    envs = make_vec_env(CounterEnv, 1, autoreset_mode=AutoresetMode.DISABLED)
    with pytest.raises(ValueError, match="DISABLED"):
        train_ppo(envs, ValueIsObs(), PPOConfig(num_steps=4), total_steps=4)


# ---------------------------------------------------------------- Dict observations / WorkerNet


@pytest.mark.parametrize("proprio", [True, False])
def test_train_ppo_runs_on_dict_images(proprio: bool) -> None:
    torch.manual_seed(0)
    envs = make_vec_env(lambda: ImageEnv(proprio), 2)
    net = WorkerNet.from_spaces(envs.single_observation_space, envs.single_action_space)
    assert net.use_proprio == proprio
    buf = RolloutBuffer(4, 2, envs.single_observation_space, (6,))
    assert buf.obs["image"].dtype == torch.uint8 and buf.obs["image"].shape == (4, 2, 4, 84, 84, 3)
    before = [p.detach().clone() for p in net.parameters()]
    seen: list[dict] = []
    cfg = PPOConfig(num_steps=8, minibatch_size=8, update_epochs=2, seed=1)
    st = train_ppo(envs, net, cfg, total_steps=32, callback=seen.append)
    envs.close()
    assert st["global_step"] == 32 and len(st["updates"]) == 2 == len(seen)
    assert st["episode_lengths"] and all(n == 5 for n in st["episode_lengths"])
    assert len(st["episode_success"]) == len(st["episode_returns"])
    assert st["steps_per_second"] > 0
    for k in ("pg_loss", "v_loss", "entropy", "approx_kl", "clipfrac", "learning_rate"):
        assert math.isfinite(seen[0][k])
    assert any(not torch.equal(a, b) for a, b in zip(before, net.parameters(), strict=True))


def test_callback_can_stop_and_threads_are_restored() -> None:
    torch.manual_seed(0)
    envs = make_vec_env(PointEnv, 2)
    threads = torch.get_num_threads()
    cfg = PPOConfig(num_steps=16, minibatch_size=16, torch_threads=2, torch_threads_act=1)
    st = train_ppo(envs, MLPActorCritic(2, 2), cfg, total_steps=32 * 10, callback=lambda s: False)
    assert len(st["updates"]) == 1 and st["global_step"] == 32
    assert torch.get_num_threads() == threads


def test_train_ppo_is_deterministic_with_seed() -> None:
    def run() -> list[float]:
        torch.manual_seed(0)
        envs = make_vec_env(PointEnv, 2)
        net = MLPActorCritic(2, 2)
        train_ppo(envs, net, PPOConfig(num_steps=16, minibatch_size=16, seed=3), total_steps=64)
        return [float(p.detach().sum()) for p in net.parameters()]

    assert run() == run()


# ---------------------------------------------------------------- learning progress


def test_ppo_learns_point_to_origin() -> None:
    torch.manual_seed(0)
    net = MLPActorCritic(2, 2)
    before = evaluate_policy(PointEnv(), net, episodes=20, seed=100)
    envs = make_vec_env(PointEnv, 8)
    st = train_ppo(envs, net, PPOConfig(seed=0), total_steps=20_000)
    envs.close()
    after = evaluate_policy(PointEnv(), net, episodes=20, seed=100)
    assert st["global_step"] == 19 * 1024
    assert np.mean(before["success"]) <= 0.2
    assert np.mean(after["success"]) >= 0.9
    assert after["mean_return"] > before["mean_return"] + 1.0
    curve = [u["mean_return"] for u in st["updates"]]
    assert np.mean(curve[-3:]) > np.mean(curve[:3]) + 0.5
