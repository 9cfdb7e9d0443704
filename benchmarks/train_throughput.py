"""PPO training throughput with images: our `train_ppo` beside Stable-Baselines3 and the compute limit.

All in one run, on the same env (`FrameStackImage(SubtaskEnv("right.hand -> crossbar.1",
inputs="vision+proprio"), 4)`, 8 envs) with the same PPO settings (n_steps 128, minibatch 256,
4 epochs) and networks of the same size (Nature CNN on the 12-channel stacked image, concatenated
with proprio, FC 512, shared trunk, Gaussian actor and critic heads). Prints the median over
`--repeats` runs (interleaved, so load drift hits every row alike) of:

* env only: the 8-env vector env with random actions (gymnasium `SyncVectorEnv`, and SB3's
  `DummyVecEnv` with the image reshaped to (84, 84, 12));
* ours: `flatland_tools.agents.ppo.train.train_ppo` with `WorkerNet`;
* ours, overlapped: `flatland_tools.agents.ppo.overlapped.OverlappedPPO`, the same PPO with the envs
  and acting in a second process while this one updates (policy lag of one update; two cores);
* SB3: `PPO("MultiInputPolicy")` with an equivalent features extractor, timing `model.learn` only;
* limit: forward + backward + Adam samples/s of `WorkerNet` on minibatches of 256 random stacked
  observations, divided by the 4 epochs: the steps/s of a PPO whose env and acting were free;
* synchronous bound: the steps/s of a PPO that does nothing but step the env, act (a forward pass
  without gradients on 8 observations, measured here too) and update, one after the other;

and the ratios ours/SB3, ours/limit and SB3/limit, for synchronous and overlapped PPO. The
synchronous rows use one core; the overlapped row uses two (one torch thread in each process).

    .venv/bin/python benchmarks/train_throughput.py [--steps 8192] [--repeats 3] [--threads 1]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import DummyVecEnv
from torch import nn

from flatland_tools.agents.networks import WorkerNet, nature_cnn
from flatland_tools.agents.ppo.overlapped import OverlappedPPO
from flatland_tools.agents.ppo.train import PPOConfig, make_vec_env, ppo_loss, train_ppo
from flatland_tools.envs import FrameStackImage, SubtaskEnv

NUM_ENVS, NUM_STEPS, EPOCHS, MINIBATCH = 8, 128, 4, 256
LR, ADAM_EPS = 2.5e-4, 1e-8


def make_env() -> gym.Env:
    return FrameStackImage(SubtaskEnv(macro_step="right.hand -> crossbar.1", inputs="vision+proprio"), 4)


class ChannelStackImage(gym.ObservationWrapper):
    """(F, H, W, C) uint8 stacked image -> (H, W, F*C), channels frame-major (f0.R, f0.G, f0.B, f1.R, ...).

    That is the channel order `WorkerNet`'s `preprocess_image` builds, so after SB3's own
    channel-last -> channel-first transpose and /255 both networks see the same input tensor.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        space = env.observation_space
        assert isinstance(space, spaces.Dict)
        f, h, w, c = space["image"].shape
        self.observation_space = spaces.Dict({**space.spaces, "image": spaces.Box(0, 255, (h, w, f * c), np.uint8)})

    def observation(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        img = observation["image"]
        f, h, w, c = img.shape
        return {**observation, "image": np.ascontiguousarray(img.transpose(1, 2, 0, 3)).reshape(h, w, f * c)}


class WorkerExtractor(BaseFeaturesExtractor):
    """WorkerNet's trunk for SB3: Nature CNN on the (12, 84, 84) image, concat proprio, FC 512 + ReLU."""

    def __init__(self, observation_space: spaces.Dict, features_dim: int = 512) -> None:
        super().__init__(observation_space, features_dim)
        in_ch, h, w = observation_space["image"].shape  # channel-first after SB3's VecTransposeImage
        self.cnn = nature_cnn(in_ch)
        with torch.no_grad():
            n_flat = self.cnn(torch.zeros(1, in_ch, h, w)).shape[1]
        n_prop = int(np.prod(observation_space["proprio"].shape))
        self.fc = nn.Sequential(nn.Linear(n_flat + n_prop, features_dim), nn.ReLU())

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        z = self.cnn(obs["image"])  # already float in [0, 1] (normalize_images=True)
        return self.fc(torch.cat([z, obs["proprio"].float().flatten(1)], dim=1))


def n_params(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def timed(fn: Callable[[], int]) -> float:
    """Run `fn` (returns a count of steps or samples) and return count / seconds."""
    start = time.perf_counter()
    n = fn()
    return n / (time.perf_counter() - start)


def env_only_gym(steps: int) -> float:
    envs = make_vec_env(make_env, NUM_ENVS)
    envs.reset(seed=0)
    envs.action_space.seed(0)
    actions = [envs.action_space.sample() for _ in range(steps // NUM_ENVS)]

    def run() -> int:
        for a in actions:
            envs.step(a)
        return len(actions) * NUM_ENVS

    r = timed(run)
    envs.close()
    return r


def env_only_sb3(steps: int) -> float:
    venv = DummyVecEnv([lambda: ChannelStackImage(make_env()) for _ in range(NUM_ENVS)])
    venv.seed(0)
    venv.reset()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps // NUM_ENVS, NUM_ENVS, 6)).astype(np.float32)

    def run() -> int:
        for a in actions:
            venv.step(a)
        return len(actions) * NUM_ENVS

    r = timed(run)
    venv.close()
    return r


PPO_CONFIG = PPOConfig(
    num_envs=NUM_ENVS,
    num_steps=NUM_STEPS,
    update_epochs=EPOCHS,
    minibatch_size=MINIBATCH,
    anneal_lr=False,
    learning_rate=LR,
    adam_eps=ADAM_EPS,
)


def ours(steps: int) -> tuple[float, int]:
    envs = make_vec_env(make_env, NUM_ENVS)
    net = WorkerNet.from_spaces(envs.single_observation_space, envs.single_action_space)
    cfg = PPO_CONFIG
    out: dict = {}

    def run() -> int:
        out.update(train_ppo(envs, net, cfg, total_steps=steps))
        return int(out["global_step"])

    r = timed(run)
    envs.close()
    return r, n_params(net)


def ours_overlapped(steps: int) -> float:
    """Like `ours`, timing `learn` only: the collector process and its envs are built before."""
    env = make_env()
    net = WorkerNet.from_spaces(env.observation_space, env.action_space)
    env.close()
    with OverlappedPPO(make_env, net, PPO_CONFIG) as ppo:
        return timed(lambda: int(ppo.learn(steps)["global_step"]))


def sb3(steps: int) -> tuple[float, int]:
    venv = DummyVecEnv([lambda: ChannelStackImage(make_env()) for _ in range(NUM_ENVS)])
    model = PPO(
        "MultiInputPolicy",
        venv,
        learning_rate=LR,
        n_steps=NUM_STEPS,
        batch_size=MINIBATCH,
        n_epochs=EPOCHS,
        gamma=0.99,
        gae_lambda=0.95,
        clip_range=0.2,
        ent_coef=0.0,
        vf_coef=0.5,
        max_grad_norm=0.5,
        policy_kwargs={
            "features_extractor_class": WorkerExtractor,
            "features_extractor_kwargs": {"features_dim": 512},
            "net_arch": [],
            "share_features_extractor": True,
            "normalize_images": True,
            "optimizer_kwargs": {"eps": ADAM_EPS},
        },
        seed=0,
        device="cpu",
        verbose=0,
    )

    def run() -> int:
        model.learn(total_timesteps=steps)
        return int(model.num_timesteps)

    r = timed(run)
    venv.close()
    return r, n_params(model.policy)


def compute_limit(iters: int, seed: int = 0) -> float:
    """Samples/s of forward + backward (PPO loss, actor + critic) + grad clip + Adam on minibatches of 256.

    Minibatches are drawn from a pool of one rollout's worth (1024) of random uint8 stacked images
    and proprio, as the real update indexes its buffer.
    """
    env = make_env()
    net = WorkerNet.from_spaces(env.observation_space, env.action_space)
    env.close()
    opt = torch.optim.Adam(net.parameters(), lr=LR, eps=ADAM_EPS)
    g = torch.Generator().manual_seed(seed)
    pool = NUM_ENVS * NUM_STEPS
    images = torch.randint(0, 256, (pool, 4, 84, 84, 3), dtype=torch.uint8, generator=g)
    proprio = torch.randn(pool, 12, generator=g)
    actions = torch.randn(pool, 6, generator=g)
    old_logprob = torch.randn(pool, generator=g) - 8.0
    adv = torch.randn(pool, generator=g)
    returns = torch.randn(pool, generator=g)

    def step() -> None:
        mb = torch.randint(0, pool, (MINIBATCH,), generator=g)
        _, logprob, entropy, value = net.get_action_and_value(
            {"image": images[mb], "proprio": proprio[mb]}, actions[mb]
        )
        a = adv[mb]
        a = (a - a.mean()) / (a.std() + 1e-8)
        loss, _ = ppo_loss(logprob, old_logprob[mb], a, value, returns[mb], entropy, 0.2, 0.5, 0.0)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(net.parameters(), 0.5)
        opt.step()

    net.train()
    for _ in range(2):  # warm-up
        step()

    def run() -> int:
        for _ in range(iters):
            step()
        return iters * MINIBATCH

    return timed(run)


def acting_rate(iters: int, seed: int = 0) -> float:
    """Samples/s of the rollout's acting pass: `WorkerNet.get_action_and_value` without gradients on
    batches of NUM_ENVS random stacked observations (one vector step)."""
    env = make_env()
    net = WorkerNet.from_spaces(env.observation_space, env.action_space)
    env.close()
    g = torch.Generator().manual_seed(seed)
    images = torch.randint(0, 256, (NUM_ENVS, 4, 84, 84, 3), dtype=torch.uint8, generator=g)
    obs = {"image": images, "proprio": torch.randn(NUM_ENVS, 12, generator=g)}
    net.eval()

    def run() -> int:
        with torch.no_grad():
            for _ in range(iters):
                net.get_action_and_value(obs, generator=g)
        return iters * NUM_ENVS

    run()  # warm-up
    return timed(run)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=8192, help="env steps per training run (all envs)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads")
    parser.add_argument("--env-steps", type=int, default=4096, help="env steps per env-only run (all envs)")
    parser.add_argument("--limit-iters", type=int, default=16, help="minibatch updates per compute-limit run")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    names = [
        "env only (gymnasium SyncVectorEnv)",
        "env only (SB3 DummyVecEnv)",
        "ours (train_ppo)",
        "ours, overlapped (2 processes)",
        "SB3 PPO",
        "limit",
        "synchronous bound",
    ]
    rates: dict[str, list[float]] = {k: [] for k in names}
    samples: list[float] = []
    acting: list[float] = []
    sizes: dict[str, int] = {}
    t0 = time.perf_counter()
    for rep in range(args.repeats):
        rates[names[0]].append(env_only_gym(args.env_steps))
        rates[names[1]].append(env_only_sb3(args.env_steps))
        r, sizes["ours"] = ours(args.steps)
        rates[names[2]].append(r)
        rates[names[3]].append(ours_overlapped(args.steps))
        r, sizes["SB3"] = sb3(args.steps)
        rates[names[4]].append(r)
        s = compute_limit(args.limit_iters, seed=rep)
        samples.append(s)
        rates[names[5]].append(s / EPOCHS)
        acting.append(acting_rate(4 * args.limit_iters, seed=rep))
        # one env step costs at least: stepping it, acting on it, and its share of the update
        rates[names[6]].append(1.0 / (1.0 / rates[names[0]][-1] + 1.0 / acting[-1] + EPOCHS / s))
        print(
            f"repeat {rep + 1}/{args.repeats}: "
            + ", ".join(f"{k.split(' (')[0] if k.startswith('env') else k} {v[-1]:.0f}" for k, v in rates.items())
            + f" steps/s ({time.perf_counter() - t0:.0f} s so far)",
            flush=True,
        )
    if torch.get_num_threads() != args.threads:
        print(f"warning: torch threads changed to {torch.get_num_threads()} during the run")

    med = {k: statistics.median(v) for k, v in rates.items()}
    print()
    print(
        f"PPO throughput, {NUM_ENVS} envs x {NUM_STEPS} steps, minibatch {MINIBATCH}, {EPOCHS} epochs, "
        f"{args.steps} env steps per run, torch threads {args.threads}, median of {args.repeats}"
    )
    print(f"parameters: ours {sizes['ours']:,}, SB3 {sizes['SB3']:,}")
    print(f"limit: fwd+bwd+Adam {statistics.median(samples):.0f} samples/s / {EPOCHS} epochs")
    print(f"acting: forward without gradients {statistics.median(acting):.0f} samples/s at batch {NUM_ENVS}")
    print(
        "synchronous bound: 1 / (1/env + 1/acting + epochs/fwd+bwd), what a PPO that only steps, acts and updates gets"
    )
    print()
    print(f"{'':40s} {'steps/s':>9s} {'min':>9s} {'max':>9s}")
    for k in names:
        print(f"{k:40s} {med[k]:9.0f} {min(rates[k]):9.0f} {max(rates[k]):9.0f}")
    print()
    o, s, lim = med["ours (train_ppo)"], med["SB3 PPO"], med["limit"]
    ov = med["ours, overlapped (2 processes)"]
    print(f"ours / SB3:   {o / s:.2f}   overlapped / SB3:   {ov / s:.2f}")
    print(f"ours / limit: {o / lim:.2f}   overlapped / limit: {ov / lim:.2f}")
    print(f"SB3 / limit:  {s / lim:.2f}")
    bound = med["synchronous bound"]
    print(f"ours / synchronous bound: {o / bound:.2f}; synchronous bound / limit: {bound / lim:.2f}")
    print(f"total time: {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
