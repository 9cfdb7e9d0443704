"""Learning agents: PPO workers, a Double-DQN manager, curiosity bonuses, networks and buffers.

Everything here works on any gymnasium env (no backend imports). Main entry points:
:class:`WorkerNet` / :class:`MLPActorCritic` + :func:`train_ppo` (workers), :class:`QNet` +
:class:`DDQNAgent` (manager), :class:`NoveltyBonus` (the manager's curiosity reward).
"""

from flatland_tools.agents.buffers import ReplayBuffer, RolloutBuffer, obs_to_tensor
from flatland_tools.agents.curiosity import RND, NoveltyBonus, RunningMeanStd
from flatland_tools.agents.ddqn import DDQNAgent, DDQNConfig, ddqn_target, linear_schedule, train_ddqn
from flatland_tools.agents.networks import MLPActorCritic, QNet, WorkerNet, preprocess_image
from flatland_tools.agents.ppo import (
    PPOConfig,
    compute_gae,
    evaluate_policy,
    make_vec_env,
    ppo_loss,
    train_ppo,
)

__all__ = [
    "RND",
    "DDQNAgent",
    "DDQNConfig",
    "MLPActorCritic",
    "NoveltyBonus",
    "PPOConfig",
    "QNet",
    "ReplayBuffer",
    "RolloutBuffer",
    "RunningMeanStd",
    "WorkerNet",
    "compute_gae",
    "ddqn_target",
    "evaluate_policy",
    "linear_schedule",
    "make_vec_env",
    "obs_to_tensor",
    "ppo_loss",
    "preprocess_image",
    "train_ddqn",
    "train_ppo",
]
