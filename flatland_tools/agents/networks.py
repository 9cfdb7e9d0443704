"""Neural networks for the workers (PPO) and the manager (DDQN).

* :class:`WorkerNet` -- the paper's Fig. 3 network (Li & Choe, sec. 3.3): Nature-CNN trunk
  (conv 32@8x8/4, 64@4x4/2, 64@3x3/1, ReLU each), flatten, concatenate proprioception (optional),
  FC 512 + ReLU, then a 6-d Gaussian actor head (mean; state-independent learnable ``log_std``) and a
  1-d critic head. Actor and critic share the trunk by default, as in the paper ("Both the actor and
  the critic share the same network architecture and parameters"); ``shared_trunk=False`` gives each
  its own copy of the trunk.
* :class:`MLPActorCritic` -- the same actor-critic interface on a flat ``Box`` observation (CleanRL's
  continuous-action MLP), for toy environments and fast tests.
* :class:`QNet` -- the manager's MLP: Linear(n,128)-ReLU-Linear(128,128)-ReLU-Linear(128,n_actions).

Both actor-critics implement the interface that :func:`flatland_tools.agents.ppo.train.train_ppo` uses::

    value = net.get_value(obs)                                       # (B,)
    action, logprob, entropy, value = net.get_action_and_value(obs)  # (B, A), (B,), (B,), (B,)

Observations are a tensor (``Box`` spaces) or a mapping of tensors (``Dict`` spaces) with a leading
batch axis. Worker images arrive as uint8 ``(B, F, H, W, C)`` (gymnasium ``FrameStackObservation``:
frames on a leading axis, channel-last) and are turned into float ``(B, F*C, H, W)`` in [0, 1] inside
the network (:func:`preprocess_image`), so buffers can keep uint8.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn
from torch.distributions import Normal

Obs = torch.Tensor | Mapping[str, torch.Tensor]

__all__ = [
    "MLPActorCritic",
    "Obs",
    "QNet",
    "WorkerNet",
    "layer_init",
    "nature_cnn",
    "preprocess_image",
]


def layer_init(layer: nn.Module, std: float = math.sqrt(2), bias_const: float = 0.0) -> nn.Module:
    """Orthogonal weight init with gain ``std`` and constant bias (CleanRL's ``layer_init``)."""
    nn.init.orthogonal_(layer.weight, std)  # type: ignore[arg-type]
    nn.init.constant_(layer.bias, bias_const)  # type: ignore[arg-type]
    return layer


def preprocess_image(image: torch.Tensor) -> torch.Tensor:
    """Turn a batch of channel-last images into a float, channel-first tensor in [0, 1].

    Args:
        image: ``(B, F, H, W, C)`` stacked frames (frames on a leading axis, as gymnasium's
            ``FrameStackObservation`` gives) or ``(B, H, W, C)`` single frames; values in [0, 255]
            (uint8, or float on the same scale).

    Returns:
        float32 ``(B, F*C, H, W)`` (channels ordered frame-major: f0.R, f0.G, f0.B, f1.R, ...) or
        ``(B, C, H, W)``, divided by 255.
    """
    # Reorder while still uint8 (4x less memory traffic) and hand the convolutions a contiguous
    # channel-first tensor; converting first and permuting floats was the slowest part of a forward.
    if image.dim() == 5:
        b, f, h, w, c = image.shape
        x = image.permute(0, 1, 4, 2, 3).reshape(b, f * c, h, w)
    elif image.dim() == 4:
        x = image.permute(0, 3, 1, 2)
    else:
        raise ValueError(f"expected image of shape (B, F, H, W, C) or (B, H, W, C), got {tuple(image.shape)}")
    return x.contiguous().float().div_(255.0)


def image_channels(image_shape: Sequence[int]) -> tuple[int, int, int]:
    """``(channels, H, W)`` seen by the conv net for an unbatched image shape ``(F,H,W,C)`` or ``(H,W,C)``."""
    if len(image_shape) == 4:
        f, h, w, c = image_shape
        return f * c, h, w
    if len(image_shape) == 3:
        h, w, c = image_shape
        return c, h, w
    raise ValueError(f"image shape must be (F, H, W, C) or (H, W, C), got {tuple(image_shape)}")


def nature_cnn(in_channels: int) -> nn.Sequential:
    """The paper's conv stack: 32@8x8 s4, 64@4x4 s2, 64@3x3 s1, ReLU after each, then flatten."""
    return nn.Sequential(
        layer_init(nn.Conv2d(in_channels, 32, 8, stride=4)),
        nn.ReLU(),
        layer_init(nn.Conv2d(32, 64, 4, stride=2)),
        nn.ReLU(),
        layer_init(nn.Conv2d(64, 64, 3, stride=1)),
        nn.ReLU(),
        nn.Flatten(),
    )


class _GaussianActorCritic(nn.Module):
    """Shared Gaussian-policy logic; subclasses implement ``forward(obs) -> (mean, value)``."""

    log_std: nn.Parameter

    def forward(self, obs: Obs) -> tuple[torch.Tensor, torch.Tensor]:  # pragma: no cover - abstract
        raise NotImplementedError

    def get_value(self, obs: Obs) -> torch.Tensor:
        """State value, shape ``(B,)``."""
        return self.forward(obs)[1]

    def distribution(self, obs: Obs) -> tuple[Normal, torch.Tensor]:
        """The policy ``Normal(mean (B, A), std (A,))`` and the value ``(B,)``."""
        mean, value = self.forward(obs)
        std = self.log_std.exp().expand_as(mean)
        return Normal(mean, std), value

    def get_action_and_value(
        self,
        obs: Obs,
        action: torch.Tensor | None = None,
        *,
        deterministic: bool = False,
        generator: torch.Generator | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sample (or evaluate) an action.

        Args:
            obs: batched observation (leading axis B).
            action: ``(B, A)`` actions to evaluate; sampled (or the mean, if ``deterministic``) if None.
            deterministic: return the mean instead of sampling (evaluation).
            generator: torch RNG for sampling, so rollouts do not touch the global RNG.

        Returns:
            ``action (B, A)`` (unclipped), ``logprob (B,)``, ``entropy (B,)``, ``value (B,)``.
        """
        dist, value = self.distribution(obs)
        if action is None:
            if deterministic:
                action = dist.mean
            else:
                noise = torch.randn(dist.mean.shape, generator=generator, device=dist.mean.device)
                action = dist.mean + dist.stddev * noise
        return action, dist.log_prob(action).sum(-1), dist.entropy().sum(-1), value


class WorkerNet(_GaussianActorCritic):
    """The paper's worker network (Fig. 3): CNN on stacked frames (+ proprio), FC 512, Gaussian actor, critic.

    Args:
        image_shape: unbatched image shape, ``(F, H, W, C)`` (default ``(4, 84, 84, 3)``) or ``(H, W, C)``.
        action_dim: size of the Gaussian action (6 joint commands).
        proprio_dim: size of the ``proprio`` vector (12: joint angles and velocities of both arms);
            a stacked ``(F, 12)`` proprio is flattened, so pass ``F * 12`` for it.
        use_proprio: vision + proprioception (True) or vision only (False; ``proprio`` is ignored).
        hidden: width of the fully connected layer (512).
        shared_trunk: actor and critic share conv + FC layers (paper) or each has its own copy.
        log_std_init: initial value of the state-independent ``log_std``.
        image_key / proprio_key: keys of the Dict observation.

    ``forward(obs)`` takes a mapping with ``image`` uint8 ``(B, *image_shape)`` and, if ``use_proprio``,
    ``proprio`` float ``(B, proprio_dim)``; a bare image tensor is accepted in vision-only mode.
    It returns ``mean (B, action_dim)`` and ``value (B,)``.
    """

    def __init__(
        self,
        image_shape: Sequence[int] = (4, 84, 84, 3),
        action_dim: int = 6,
        proprio_dim: int = 12,
        use_proprio: bool = True,
        hidden: int = 512,
        shared_trunk: bool = True,
        log_std_init: float = 0.0,
        image_key: str = "image",
        proprio_key: str = "proprio",
    ) -> None:
        super().__init__()
        self.image_shape = tuple(int(s) for s in image_shape)
        self.action_dim = int(action_dim)
        self.use_proprio = bool(use_proprio)
        self.proprio_dim = int(proprio_dim) if use_proprio else 0
        self.shared_trunk = bool(shared_trunk)
        self.image_key, self.proprio_key = image_key, proprio_key
        in_ch, h, w = image_channels(self.image_shape)

        def trunk() -> tuple[nn.Sequential, nn.Sequential]:
            cnn = nature_cnn(in_ch)
            with torch.no_grad():
                n_flat = cnn(torch.zeros(1, in_ch, h, w)).shape[1]
            fc = nn.Sequential(layer_init(nn.Linear(n_flat + self.proprio_dim, hidden)), nn.ReLU())
            return cnn, fc

        self.cnn, self.fc = trunk()
        if not self.shared_trunk:
            self.critic_cnn, self.critic_fc = trunk()
        self.actor_mean = layer_init(nn.Linear(hidden, self.action_dim), std=0.01)
        self.critic = layer_init(nn.Linear(hidden, 1), std=1.0)
        self.log_std = nn.Parameter(torch.full((self.action_dim,), float(log_std_init)))

    @classmethod
    def from_spaces(cls, observation_space: gym.Space, action_space: gym.Space, **kwargs: Any) -> WorkerNet:
        """Build from (single-env) spaces: a ``Dict`` with ``image`` (+ ``proprio``) or an image ``Box``.

        ``use_proprio`` defaults to whether the observation has a ``proprio`` key; other keyword
        arguments go to the constructor.
        """
        image_key = kwargs.get("image_key", "image")
        proprio_key = kwargs.get("proprio_key", "proprio")
        if isinstance(observation_space, gym.spaces.Dict):
            image_shape = observation_space[image_key].shape
            has_p = proprio_key in observation_space.spaces
            kwargs.setdefault("use_proprio", has_p)
            if kwargs["use_proprio"]:
                kwargs.setdefault("proprio_dim", int(np.prod(observation_space[proprio_key].shape)))
        else:
            image_shape = observation_space.shape
            kwargs.setdefault("use_proprio", False)
        assert image_shape is not None and action_space.shape is not None
        return cls(image_shape=image_shape, action_dim=int(np.prod(action_space.shape)), **kwargs)

    def _split(self, obs: Obs) -> tuple[torch.Tensor, torch.Tensor | None]:
        if isinstance(obs, torch.Tensor):
            if self.use_proprio:
                raise ValueError("use_proprio=True needs a Dict observation with 'image' and 'proprio'")
            return obs, None
        image = obs[self.image_key]
        proprio = obs[self.proprio_key].float().flatten(1) if self.use_proprio else None
        return image, proprio

    @staticmethod
    def _embed(cnn: nn.Module, fc: nn.Module, x: torch.Tensor, proprio: torch.Tensor | None) -> torch.Tensor:
        z = cnn(x)
        if proprio is not None:
            z = torch.cat([z, proprio], dim=1)
        return fc(z)

    def forward(self, obs: Obs) -> tuple[torch.Tensor, torch.Tensor]:
        """``mean (B, action_dim)`` and ``value (B,)`` for a batched observation."""
        image, proprio = self._split(obs)
        x = preprocess_image(image)
        z = self._embed(self.cnn, self.fc, x, proprio)
        zc = z if self.shared_trunk else self._embed(self.critic_cnn, self.critic_fc, x, proprio)
        return self.actor_mean(z), self.critic(zc).squeeze(-1)


class MLPActorCritic(_GaussianActorCritic):
    """CleanRL's continuous-action MLP actor-critic on a flat ``Box`` observation.

    Separate actor and critic MLPs (``obs_dim -> hidden -> hidden``, tanh), a Gaussian actor with a
    state-independent ``log_std``, and a critic. ``forward(obs (B, obs_dim))`` returns
    ``mean (B, action_dim)`` and ``value (B,)``.
    """

    def __init__(self, obs_dim: int, action_dim: int, hidden: int = 64, log_std_init: float = 0.0) -> None:
        super().__init__()

        def mlp(out: int, std: float) -> nn.Sequential:
            return nn.Sequential(
                layer_init(nn.Linear(obs_dim, hidden)),
                nn.Tanh(),
                layer_init(nn.Linear(hidden, hidden)),
                nn.Tanh(),
                layer_init(nn.Linear(hidden, out), std=std),
            )

        self.actor_mean = mlp(action_dim, 0.01)
        self.critic = mlp(1, 1.0)
        self.log_std = nn.Parameter(torch.full((action_dim,), float(log_std_init)))

    def forward(self, obs: Obs) -> tuple[torch.Tensor, torch.Tensor]:
        """``mean (B, action_dim)`` and ``value (B,)`` for ``obs (B, obs_dim)``."""
        if not isinstance(obs, torch.Tensor):
            raise TypeError("MLPActorCritic expects a flat Box observation tensor (B, obs_dim)")
        x = obs.float().flatten(1)
        return self.actor_mean(x), self.critic(x).squeeze(-1)


class QNet(nn.Module):
    """The manager's Q-network (paper sec. 3.3): three fully connected layers, hidden 128, ReLU between.

    ``forward(obs (B, obs_dim)) -> q (B, n_actions)``. ``self.net`` is
    ``Linear(obs_dim, h) - ReLU - Linear(h, h) - ReLU - Linear(h, n_actions)`` with PyTorch's default
    initialisation.
    """

    def __init__(self, obs_dim: int, n_actions: int, hidden: int = 128) -> None:
        super().__init__()
        self.obs_dim, self.n_actions = int(obs_dim), int(n_actions)
        self.net = nn.Sequential(
            nn.Linear(self.obs_dim, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, self.n_actions),
        )

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Q-values ``(B, n_actions)`` for ``obs (B, obs_dim)`` (any numeric dtype; cast to float)."""
        return self.net(obs.float().flatten(1))
