"""Overlapped PPO: the policy lag of one update checked by hand, determinism, learning, clear errors."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from flatland_tools.agents.networks import MLPActorCritic
from flatland_tools.agents.ppo.overlapped import OverlappedPPO
from flatland_tools.agents.ppo.train import PPOConfig, evaluate_policy
from tests.agents.test_ppo import PointEnv


class BrokenEnv(PointEnv):
    """Fails on its 20th step, as a buggy env would inside the collector process."""

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.calls = getattr(self, "calls", 0) + 1
        if self.calls == 20:
            raise ValueError("broken env step")
        return super().step(action)


def test_rollout_is_collected_with_the_weights_from_before_the_last_update() -> None:
    torch.manual_seed(0)
    net = MLPActorCritic(2, 2)
    snapshots = [{k: v.clone() for k, v in net.state_dict().items()}]  # w_0
    cfg = PPOConfig(num_envs=2, num_steps=16, minibatch_size=16, seed=0, learning_rate=1e-2)
    with OverlappedPPO(PointEnv, net, cfg) as ppo:
        ppo.learn(32 * 4, callback=lambda _: snapshots.append({k: v.clone() for k, v in net.state_dict().items()}))
        last = ppo.buffers[(4 - 1) % 2]  # rollout 4 (index 3), trained by update 4
        behaviour = MLPActorCritic(2, 2)
        behaviour.load_state_dict(snapshots[2])  # weights after update 2 = before update 3
        with torch.no_grad():
            _, logprob, _, value = behaviour.get_action_and_value(last.obs.reshape(-1, 2), last.actions.reshape(-1, 2))
        assert torch.allclose(logprob, last.logprobs.reshape(-1), atol=1e-5)
        assert torch.allclose(value, last.values.reshape(-1), atol=1e-5)
        newest = MLPActorCritic(2, 2)
        newest.load_state_dict(snapshots[3])
        with torch.no_grad():
            _, other, _, _ = newest.get_action_and_value(last.obs.reshape(-1, 2), last.actions.reshape(-1, 2))
        assert not torch.allclose(other, last.logprobs.reshape(-1), atol=1e-3)


def test_overlapped_ppo_is_deterministic_with_seed() -> None:
    def run() -> list[float]:
        torch.manual_seed(0)
        net = MLPActorCritic(2, 2)
        with OverlappedPPO(PointEnv, net, PPOConfig(num_envs=2, num_steps=16, minibatch_size=16, seed=3)) as ppo:
            result = ppo.learn(32 * 3)
        assert result["global_step"] == 96 and len(result["updates"]) == 3
        return [float(p.detach().sum()) for p in net.parameters()]

    assert run() == run()


def test_overlapped_ppo_learns_point_to_origin() -> None:
    torch.manual_seed(0)
    net = MLPActorCritic(2, 2)
    before = evaluate_policy(PointEnv(), net, episodes=20, seed=100)
    with OverlappedPPO(PointEnv, net, PPOConfig(seed=0)) as ppo:
        st = ppo.learn(20_000)
    after = evaluate_policy(PointEnv(), net, episodes=20, seed=100)
    assert st["global_step"] == 19 * 1024
    assert np.mean(before["success"]) <= 0.2
    assert np.mean(after["success"]) >= 0.9
    curve = [u["mean_return"] for u in st["updates"]]
    assert np.mean(curve[-3:]) > np.mean(curve[:3]) + 0.5
    assert all(0 < s <= st["global_step"] for s in st["episode_end_steps"])


def test_callback_stops_and_learn_goes_on() -> None:
    net = MLPActorCritic(2, 2)
    with OverlappedPPO(PointEnv, net, PPOConfig(num_envs=2, num_steps=16, minibatch_size=16)) as ppo:
        first = ppo.learn(32 * 10, callback=lambda s: False)
        second = ppo.learn(32 * 2)
    assert len(first["updates"]) == 1 and first["global_step"] == 32
    assert len(second["updates"]) == 2 and ppo.global_step == 96


def test_lambda_env_fn_is_refused_by_name() -> None:
    with pytest.raises(TypeError, match="env_fn must be picklable"):
        OverlappedPPO(lambda: PointEnv(), MLPActorCritic(2, 2))


def test_discrete_actions_are_refused() -> None:
    with pytest.raises(TypeError, match="Box"):
        OverlappedPPO(DiscreteEnv, MLPActorCritic(2, 2))


def test_collector_failure_reaches_the_learner_with_its_traceback() -> None:
    with OverlappedPPO(BrokenEnv, MLPActorCritic(2, 2), PPOConfig(num_envs=1, num_steps=16, minibatch_size=16)) as ppo:
        with pytest.raises(RuntimeError, match="broken env step"):
            ppo.learn(16 * 4)
        assert not ppo._process.is_alive()


class DiscreteEnv(PointEnv):
    def __init__(self) -> None:
        super().__init__()
        self.action_space = gym.spaces.Discrete(3)


OWNER = """
import sys, time
from flatland_tools.agents.networks import MLPActorCritic
from flatland_tools.agents.ppo.overlapped import OverlappedPPO
from flatland_tools.agents.ppo.train import PPOConfig
from tests.agents.test_ppo import PointEnv

ppo = OverlappedPPO(PointEnv, MLPActorCritic(2, 2), PPOConfig(num_envs=2, num_steps=16, minibatch_size=16))
print(ppo._process.pid, flush=True)
time.sleep(600)
"""


def test_the_collector_ends_when_its_owner_is_killed() -> None:
    root = Path(__file__).resolve().parents[2]
    owner = subprocess.Popen([sys.executable, "-c", OWNER], cwd=root, stdout=subprocess.PIPE, text=True)
    try:
        collector = int(owner.stdout.readline())
        os.kill(owner.pid, signal.SIGKILL)
        owner.wait()
        deadline = time.time() + 10
        while time.time() < deadline:
            try:
                os.kill(collector, 0)
            except ProcessLookupError:
                break
            stat = Path(f"/proc/{collector}/stat")
            if stat.exists() and stat.read_text().split(") ")[-1].split()[0] == "Z":
                break
            time.sleep(0.1)
        else:
            raise AssertionError("the collector outlived its owner")
    finally:
        owner.kill()
