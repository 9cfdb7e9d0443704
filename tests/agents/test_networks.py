"""Worker (Fig. 3) and manager networks: shapes, image scaling, init, layer structure."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from gymnasium import spaces
from torch import nn

from flatland_tools.agents.networks import MLPActorCritic, QNet, WorkerNet, preprocess_image


def _obs(batch: int = 2, proprio: bool = True, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    obs = {"image": torch.randint(0, 256, (batch, 4, 84, 84, 3), dtype=torch.uint8, generator=g)}
    if proprio:
        obs["proprio"] = torch.randn(batch, 12, generator=g)
    return obs


def test_preprocess_image_scales_and_orders_channels() -> None:
    img = torch.zeros(2, 4, 84, 84, 3, dtype=torch.uint8)
    img[:, 1, :, :, 2] = 255  # frame 1, blue
    x = preprocess_image(img)
    assert x.shape == (2, 12, 84, 84) and x.dtype == torch.float32
    assert torch.all(x[:, 5] == 1.0)  # frame-major: index = frame * 3 + channel
    assert x.sum() == x[:, 5].sum()
    single = preprocess_image(torch.full((3, 84, 84, 3), 255, dtype=torch.uint8))
    assert single.shape == (3, 3, 84, 84) and float(single.max()) == 1.0
    with pytest.raises(ValueError):
        preprocess_image(torch.zeros(84, 84))


@pytest.mark.parametrize("use_proprio", [True, False])
def test_worker_net_shapes(use_proprio: bool) -> None:
    torch.manual_seed(0)
    net = WorkerNet(use_proprio=use_proprio)
    obs = _obs(proprio=use_proprio)
    mean, value = net(obs)
    assert mean.shape == (2, 6) and value.shape == (2,)
    action, logprob, entropy, v = net.get_action_and_value(obs)
    assert action.shape == (2, 6) and logprob.shape == (2,) and entropy.shape == (2,) and v.shape == (2,)
    assert net.get_value(obs).shape == (2,)
    # Fig. 3: 64 x 7 x 7 conv features (+ 12 proprio) -> FC 512
    assert net.fc[0].in_features == 64 * 7 * 7 + (12 if use_proprio else 0)
    assert net.fc[0].out_features == 512
    convs = [m for m in net.cnn if isinstance(m, nn.Conv2d)]
    assert [(c.in_channels, c.out_channels, c.kernel_size, c.stride) for c in convs] == [
        (12, 32, (8, 8), (4, 4)),
        (32, 64, (4, 4), (2, 2)),
        (64, 64, (3, 3), (1, 1)),
    ]
    assert net.log_std.shape == (6,)  # state-independent


def test_worker_net_vision_only_ignores_proprio_and_takes_bare_tensor() -> None:
    torch.manual_seed(0)
    net = WorkerNet(use_proprio=False)
    obs = _obs(proprio=True)
    m1, v1 = net(obs)
    m2, _ = net({"image": obs["image"]})
    m3, v3 = net(obs["image"])
    assert torch.equal(m1, m2) and torch.equal(m1, m3) and torch.equal(v1, v3)
    with pytest.raises(ValueError):
        WorkerNet(use_proprio=True)(obs["image"])


def test_worker_net_sees_scaled_images() -> None:
    torch.manual_seed(0)
    net = WorkerNet()
    seen: list[torch.Tensor] = []
    net.cnn.register_forward_pre_hook(lambda _m, args: seen.append(args[0]))
    obs = _obs()
    obs["image"][:] = 255
    net(obs)
    assert seen[0].dtype == torch.float32 and seen[0].shape == (2, 12, 84, 84)
    assert float(seen[0].max()) == 1.0 and float(seen[0].min()) == 1.0


def test_worker_net_uses_proprio() -> None:
    torch.manual_seed(0)
    net = WorkerNet()
    obs = _obs()
    obs2 = {"image": obs["image"], "proprio": obs["proprio"] + 1.0}
    assert not torch.allclose(net(obs)[1], net(obs2)[1])


def test_worker_net_shared_and_separate_trunks() -> None:
    torch.manual_seed(0)
    shared, separate = WorkerNet(), WorkerNet(shared_trunk=False)
    n_shared = sum(p.numel() for p in shared.parameters())
    n_sep = sum(p.numel() for p in separate.parameters())
    trunk = sum(p.numel() for p in shared.cnn.parameters()) + sum(p.numel() for p in shared.fc.parameters())
    assert n_sep == n_shared + trunk
    # separate trunks: the critic loss does not reach the actor's trunk
    separate.get_value(_obs()).sum().backward()
    assert all(p.grad is None for p in separate.cnn.parameters())
    assert all(p.grad is not None for p in separate.critic_cnn.parameters())


def test_worker_net_orthogonal_init() -> None:
    torch.manual_seed(0)
    net = WorkerNet()
    w = net.actor_mean.weight  # (6, 512), gain 0.01: rows orthogonal with norm 0.01
    assert torch.allclose(w @ w.T, 1e-4 * torch.eye(6), atol=1e-7)
    c = net.critic.weight
    assert torch.allclose(c @ c.T, torch.ones(1, 1), atol=1e-5)
    assert torch.all(net.actor_mean.bias == 0) and torch.all(net.critic.bias == 0)
    mean, _ = net(_obs())
    assert mean.abs().max() < 0.5  # near-zero initial actions


def test_worker_net_from_spaces() -> None:
    obs_space = spaces.Dict(
        {
            "image": spaces.Box(0, 255, (4, 84, 84, 3), np.uint8),
            "proprio": spaces.Box(-np.inf, np.inf, (12,), np.float32),
        }
    )
    act_space = spaces.Box(-1, 1, (6,), np.float32)
    net = WorkerNet.from_spaces(obs_space, act_space)
    assert net.use_proprio and net.proprio_dim == 12 and net.action_dim == 6
    vision = WorkerNet.from_spaces(spaces.Dict({"image": obs_space["image"]}), act_space)
    assert not vision.use_proprio
    assert WorkerNet.from_spaces(obs_space, act_space, use_proprio=False).fc[0].in_features == 3136


def test_mlp_actor_critic_shapes() -> None:
    net = MLPActorCritic(3, 2)
    obs = torch.randn(5, 3)
    a, lp, ent, v = net.get_action_and_value(obs)
    assert a.shape == (5, 2) and lp.shape == (5,) and ent.shape == (5,) and v.shape == (5,)
    det, *_ = net.get_action_and_value(obs, deterministic=True)
    assert torch.equal(det, net(obs)[0])
    # log-prob of a given action under N(mean, exp(log_std))
    _, lp2, _, _ = net.get_action_and_value(obs, a)
    ref = torch.distributions.Normal(net(obs)[0], net.log_std.exp()).log_prob(a).sum(-1)
    assert torch.allclose(lp2, ref)


def test_sampling_with_generator_is_reproducible() -> None:
    net = MLPActorCritic(3, 2)
    obs = torch.randn(4, 3)
    a1 = net.get_action_and_value(obs, generator=torch.Generator().manual_seed(7))[0]
    a2 = net.get_action_and_value(obs, generator=torch.Generator().manual_seed(7))[0]
    assert torch.equal(a1, a2)


def test_qnet_structure() -> None:
    q = QNet(10, 31)
    layers = list(q.net)
    assert [type(m) for m in layers] == [nn.Linear, nn.ReLU, nn.Linear, nn.ReLU, nn.Linear]
    dims = [(m.in_features, m.out_features) for m in layers if isinstance(m, nn.Linear)]
    assert dims == [(10, 128), (128, 128), (128, 31)]
    out = q(torch.zeros(7, 10, dtype=torch.bool))  # connection bits of any dtype
    assert out.shape == (7, 31) and out.dtype == torch.float32
