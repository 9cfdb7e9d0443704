"""DDQN manager: target by hand (SMDP discount, done mask), replay ring buffer, checkpoints, a chain MDP."""

from __future__ import annotations

import io

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces

from flatland_tools.agents.buffers import ReplayBuffer
from flatland_tools.agents.manager.ddqn import DDQNAgent, DDQNConfig, ddqn_target, linear_schedule, train_ddqn


class ChainEnv(gym.Env):
    """5-state chain, start at 0, one-hot obs. Action 1 moves right (reward 1 and the end at state 4);
    action 0 quits at once with reward 0.1. A random policy reaches the end 1 time in 16."""

    def __init__(self, n: int = 5) -> None:
        self.n = n
        self.observation_space = spaces.Box(0, 1, (n,), np.float32)
        self.action_space = spaces.Discrete(2)

    def _obs(self) -> np.ndarray:
        o = np.zeros(self.n, np.float32)
        o[self.s] = 1.0
        return o

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.s = 0
        return self._obs(), {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        if action == 0:
            return self._obs(), 0.1, True, False, {"is_success": False, "duration": 1}
        self.s += 1
        goal = self.s == self.n - 1
        return self._obs(), 1.0 if goal else 0.0, goal, False, {"is_success": goal, "duration": 1}


def _greedy_return(agent: DDQNAgent) -> float:
    env = ChainEnv()
    obs, _ = env.reset(seed=0)
    total, done = 0.0, False
    while not done:
        obs, r, term, trunc, _ = env.step(agent.act(obs, epsilon=0.0))
        total, done = total + r, term or trunc
    return total


def test_ddqn_target_by_hand() -> None:
    reward = torch.tensor([1.0, 0.5, 2.0])
    q_online = torch.tensor([[1.0, 3.0], [2.0, 0.0], [5.0, 4.0]])  # argmax: 1, 0, 0
    q_target = torch.tensor([[10.0, 20.0], [30.0, 40.0], [50.0, 60.0]])
    done = torch.tensor([0.0, 0.0, 1.0])
    durations = torch.tensor([1.0, 3.0, 2.0])
    y = ddqn_target(reward, q_online, q_target, done, 0.9**durations)
    # 1 + 0.9 * 20 ; 0.5 + 0.9^3 * 30 (online picks action 0, not the target's argmax 1) ; 2 (done)
    assert torch.allclose(y, torch.tensor([19.0, 0.5 + 0.729 * 30.0, 2.0]))
    y_scalar = ddqn_target(reward, q_online, q_target, done, 0.9)
    assert torch.allclose(y_scalar, torch.tensor([19.0, 27.5, 2.0]))


def test_ddqn_target_with_mask_by_hand() -> None:
    reward = torch.tensor([1.0, 0.5])
    q_online = torch.tensor([[1.0, 3.0], [2.0, 0.0]])  # unmasked argmax: 1, 0
    q_target = torch.tensor([[10.0, 20.0], [30.0, 40.0]])
    mask = torch.tensor([[True, False], [False, False]])  # row 0: only action 0; row 1: none -> all
    y = ddqn_target(reward, q_online, q_target, torch.zeros(2), 0.5, mask)
    assert torch.allclose(y, torch.tensor([1.0 + 0.5 * 10.0, 0.5 + 0.5 * 30.0]))


def test_act_keeps_to_the_mask() -> None:
    agent = DDQNAgent(3, 4, DDQNConfig(seed=0))
    mask = np.array([False, True, False, True])
    obs = np.zeros(3, np.float32)
    for eps in (0.0, 1.0):
        assert {agent.act(obs, eps, mask) for _ in range(50)} <= {1, 3}
    assert {agent.act(obs, 1.0, mask) for _ in range(50)} == {1, 3}
    with pytest.raises(ValueError, match="mask"):
        agent.act(obs, 0.0, np.zeros(4, bool))


@pytest.mark.parametrize("smdp", [True, False])
def test_agent_update_uses_smdp_discount(smdp: bool) -> None:
    cfg = DDQNConfig(learning_rate=0.0, learning_starts=0, batch_size=1, gamma=0.9, smdp_discount=smdp)
    agent = DDQNAgent(3, 2, cfg)
    obs, nxt = np.array([1, 0, 0], np.float32), np.array([0, 1, 0], np.float32)
    agent.buffer.add(obs, 1, 0.5, nxt, False, duration=4)
    st = agent.update()
    assert st is not None
    with torch.no_grad():
        qn = agent.q(torch.as_tensor(nxt)[None])[0]
        qt = agent.q_target(torch.as_tensor(nxt)[None])[0]
        target = 0.5 + (0.9**4 if smdp else 0.9) * qt[qn.argmax()]
        q = agent.q(torch.as_tensor(obs)[None])[0, 1]
    assert st["loss"] == pytest.approx(float((q - target) ** 2), rel=1e-5)


def test_linear_schedule_and_epsilon() -> None:
    assert linear_schedule(1.0, 0.05, 100, 0) == 1.0
    assert linear_schedule(1.0, 0.05, 100, 50) == pytest.approx(0.525)
    assert linear_schedule(1.0, 0.05, 100, 1000) == 0.05
    agent = DDQNAgent(2, 3, DDQNConfig(eps_decay_steps=10))
    assert agent.epsilon() == 1.0
    for _ in range(10):
        agent.observe(np.zeros(2), 0, 0.0, np.zeros(2), False)
    assert agent.epsilon() == pytest.approx(0.05)


def test_paper_defaults() -> None:
    c = DDQNConfig()
    assert (c.learning_rate, c.buffer_size, c.batch_size, c.target_sync_every, c.gamma) == (1e-3, 1000, 4, 100, 0.99)
    assert c.adam_betas == (0.9, 0.999) and c.adam_eps == 1e-8 and c.hidden == 128
    agent = DDQNAgent(4, 31, c)
    assert agent.optimizer.defaults["betas"] == (0.9, 0.999) and agent.optimizer.defaults["eps"] == 1e-8


def test_target_sync_every_n_updates() -> None:
    agent = DDQNAgent(2, 2, DDQNConfig(target_sync_every=5, learning_starts=0, batch_size=2))
    for i in range(3):
        agent.buffer.add(np.array([i, 1.0]), i % 2, 1.0, np.array([i + 1, 1.0]), False)
    w0 = agent.q_target.net[0].weight.clone()
    for _ in range(4):
        agent.update()
    assert torch.equal(agent.q_target.net[0].weight, w0)  # not yet synced
    assert not torch.equal(agent.q.net[0].weight, w0)
    agent.update()  # 5th update syncs
    assert torch.equal(agent.q_target.net[0].weight, agent.q.net[0].weight)


def test_replay_buffer_wraparound_and_state_dict() -> None:
    buf = ReplayBuffer(3, 2)
    assert len(buf) == 0
    for i in range(5):
        buf.add([i, -i], i, float(i), [i + 1, 0], i == 4, duration=i + 1)
    assert len(buf) == 3 and buf.pos == 2
    assert buf.obs[:, 0].tolist() == [3.0, 4.0, 2.0]  # slots 0, 1 overwritten by transitions 3, 4
    assert buf.durations.tolist() == [4, 5, 3] and buf.dones.tolist() == [0.0, 1.0, 0.0]
    batch = buf.sample(3, torch.Generator().manual_seed(0))
    assert sorted(batch["actions"].tolist()) == [2, 3, 4]  # without replacement
    assert torch.equal(batch["obs"][:, 0], batch["rewards"])
    assert batch["next_obs"].shape == (3, 2) and batch["durations"].dtype == torch.int64
    assert buf.sample(10)["obs"].shape == (10, 2)  # with replacement when larger than the buffer

    f = io.BytesIO()
    torch.save(buf.state_dict(), f)
    f.seek(0)
    restored = ReplayBuffer(3, 2)
    restored.load_state_dict(torch.load(f, weights_only=True))
    assert len(restored) == 3 and restored.pos == 2 and torch.equal(restored.obs, buf.obs)
    with pytest.raises(ValueError):
        ReplayBuffer(4, 2).load_state_dict(buf.state_dict())


def test_agent_checkpoint_roundtrip_weights_only() -> None:
    agent = DDQNAgent(5, 2, DDQNConfig(seed=3, eps_decay_steps=50))
    train_ddqn(ChainEnv(), agent, 60)
    f = io.BytesIO()
    torch.save(agent.state_dict(), f)
    f.seek(0)
    state = torch.load(f, weights_only=True)
    clone = DDQNAgent(5, 2, DDQNConfig.from_dict(state["config"]))
    clone.load_state_dict(state)
    assert clone.num_steps == agent.num_steps and clone.num_updates == agent.num_updates
    assert len(clone.buffer) == len(agent.buffer)
    x = np.eye(5, dtype=np.float32)
    assert torch.equal(clone.q_values(x), agent.q_values(x))
    obs = x[0]
    assert [agent.act(obs, 0.5) for _ in range(20)] == [clone.act(obs, 0.5) for _ in range(20)]


def test_ddqn_solves_chain_better_than_random() -> None:
    agent = DDQNAgent(5, 2, DDQNConfig(eps_decay_steps=800, seed=0))  # paper defaults otherwise
    st = train_ddqn(ChainEnv(), agent, 1500, seed=0)
    early, late = np.mean(st["episode_success"][:50]), np.mean(st["episode_success"][-50:])
    assert early < 0.2  # near the random policy's 1/16
    assert late > 0.7
    assert _greedy_return(agent) == 1.0  # the greedy policy walks to the end
    q = agent.q_values(np.eye(5, dtype=np.float32))
    assert torch.all(q[:4, 1] > q[:4, 0])
    assert len(st["losses"]) > 0 and st["num_steps"] == 1500
