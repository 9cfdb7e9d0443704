"""Curiosity: the manager's count-based novelty bonus and the RND bonus."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
import torch

from flatland_tools.agents.manager.curiosity import RND, NoveltyBonus, RunningMeanStd, state_key


def test_first_visit_bonus() -> None:
    nb = NoveltyBonus(scale=2.0)
    a, b = (1, 0, 0), (1, 1, 0)
    assert nb.peek(a) == 2.0 and len(nb) == 0  # peek does not count
    assert nb(a) == 2.0
    assert nb(a) == 0.0
    assert nb(b) == 2.0
    assert nb.count(a) == 2 and nb.count(b) == 1 and nb.count((0, 0, 0)) == 0
    assert len(nb) == 2


def test_inverse_sqrt_bonus() -> None:
    nb = NoveltyBonus(scale=1.0, mode="inverse_sqrt")
    s = (0, 1)
    assert [nb(s) for _ in range(4)] == pytest.approx([1.0, 1 / math.sqrt(2), 1 / math.sqrt(3), 0.5])
    with pytest.raises(ValueError):
        NoveltyBonus(mode="bogus")


def test_state_keys_from_arrays_tuples_and_lists_agree() -> None:
    nb = NoveltyBonus()
    assert nb(np.array([1, 0, 1], dtype=np.int8)) == 1.0
    assert nb((1, 0, 1)) == 0.0
    assert nb([True, False, True]) == 0.0  # True == 1 and hash(True) == hash(1)
    assert nb(torch.tensor([1, 0, 1])) == 0.0
    key = state_key(np.array([[1, 0], [0, 1]], dtype=np.uint8))
    assert key == (1, 0, 0, 1) and all(type(k) is int for k in key)
    assert state_key((np.bool_(True), np.int64(2))) == (True, 2)


def test_novelty_state_dict_weights_only() -> None:
    nb = NoveltyBonus(scale=0.5, mode="inverse_sqrt")
    for s in [np.array([1, 0]), (0, 1), (1, 0), ("goal", 1)]:
        nb(s)
    f = io.BytesIO()
    torch.save(nb.state_dict(), f)
    f.seek(0)
    restored = NoveltyBonus()
    restored.load_state_dict(torch.load(f, weights_only=True))
    assert restored.scale == 0.5 and restored.mode == "inverse_sqrt"
    assert restored.counts == nb.counts and restored.count((1, 0)) == 2
    nb.reset()
    assert len(nb) == 0


def test_running_mean_std() -> None:
    rms = RunningMeanStd(epsilon=0.0)
    x = np.random.default_rng(0).normal(3.0, 2.0, 1000)
    for chunk in np.split(x, 10):
        rms.update(chunk)
    assert rms.mean == pytest.approx(x.mean()) and rms.std == pytest.approx(x.std())
    restored = RunningMeanStd()
    restored.load_state_dict(rms.state_dict())
    assert restored.mean == rms.mean


def test_rnd_shapes_and_frozen_target() -> None:
    torch.manual_seed(0)
    rnd = RND((4, 84, 84, 3))
    obs = torch.randint(0, 256, (3, 4, 84, 84, 3), dtype=torch.uint8)
    assert rnd(obs).shape == (3,) and rnd.intrinsic_reward(obs).shape == (3,)
    rnd.loss(obs).backward()
    assert all(p.grad is None for p in rnd.target.parameters())
    assert all(p.grad is not None for p in rnd.predictor.parameters())
    vec = RND((12,), normalize=False)
    assert vec.intrinsic_reward(torch.randn(5, 12)).shape == (5,)


def test_rnd_bonus_drops_on_seen_observations() -> None:
    torch.manual_seed(0)
    rnd = RND((2, 36, 36, 3), normalize=False)
    g = torch.Generator().manual_seed(1)
    seen = torch.randint(0, 256, (8, 2, 36, 36, 3), dtype=torch.uint8, generator=g)
    novel = torch.randint(0, 256, (8, 2, 36, 36, 3), dtype=torch.uint8, generator=g)
    novel[..., 0] = 255  # a different-looking distribution
    opt = torch.optim.Adam(rnd.predictor.parameters(), lr=1e-3)
    before = rnd.intrinsic_reward(seen).mean()
    for _ in range(100):
        opt.zero_grad()
        rnd.loss(seen).backward()
        opt.step()
    after_seen = rnd.intrinsic_reward(seen).mean()
    after_novel = rnd.intrinsic_reward(novel).mean()
    assert after_seen < 0.2 * before
    assert after_novel > 2 * after_seen


def test_rnd_normalized_reward_uses_running_std() -> None:
    torch.manual_seed(0)
    rnd = RND((6,))
    x = torch.randn(64, 6)
    raw = rnd(x).detach()
    r = rnd.intrinsic_reward(x)
    assert torch.allclose(r, raw / (rnd.reward_rms.std + 1e-8))
