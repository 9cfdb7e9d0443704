"""Learning agents, by part: `ppo` (the workers' PPO), `manager` (Double DQN, curiosity, macro-step
masks, planning), `hierarchy` (the trainer that joins them, distillation, checkpoints, evaluation and
the pipeline of ``flatland-train``), `flat` (the flat PPO baseline), and the shared `config`,
`networks`, `buffers` and `devices`.

`ppo` and `manager.ddqn` work on any gymnasium env. Re-exported here:
:class:`WorkerNet` / :class:`MLPActorCritic` + :func:`train_ppo` (workers), :class:`QNet` +
:class:`DDQNAgent` (manager), :class:`NoveltyBonus` (the manager's curiosity reward).
"""

from flatland_tools.agents.buffers import ReplayBuffer, RolloutBuffer, obs_to_tensor
from flatland_tools.agents.manager.curiosity import RND, NoveltyBonus, RunningMeanStd
from flatland_tools.agents.manager.ddqn import DDQNAgent, DDQNConfig, ddqn_target, linear_schedule, train_ddqn
from flatland_tools.agents.networks import MLPActorCritic, QNet, WorkerNet, preprocess_image
from flatland_tools.agents.ppo.train import (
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
