"""Distillation: the imitation loss by hand, and a pixel student that gets closer to its teacher."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from flatland_tools.agents.distill import DistillConfig, distill_trainer, distill_worker, imitation_loss
from flatland_tools.agents.hrl import HRLTrainer, StateKeyPolicy, profile_config
from flatland_tools.agents.networks import MLPActorCritic
from flatland_tools.world import MacroStep


def test_imitation_loss_by_hand() -> None:
    mean = torch.tensor([[0.0, 1.0], [1.0, -1.0]])
    target = torch.tensor([[1.0, 1.0], [1.0, 1.0]])
    # squared errors 1, 0, 0, 4 -> mean 1.25
    assert float(imitation_loss(mean, target)) == pytest.approx(1.25)


def test_student_loss_falls_while_imitating_a_state_teacher() -> None:
    config = profile_config("smoke", inputs="vision+proprio", worker_max_steps=40)
    trainer = HRLTrainer(config)
    macro = MacroStep("pair", "right.hand", "crossbar.0")
    student = trainer.worker(macro)
    torch.manual_seed(0)
    n_state = 12 + 2 * 8 + 16  # proprio, 8 salient points, 16 compatible pairs
    teacher_net = MLPActorCritic(n_state, 6, hidden=32)
    with torch.no_grad():  # a teacher whose actions vary with the state (a fresh actor head is ~0)
        teacher_net.actor_mean[-1].weight.normal_(0.0, 0.5)
    dcfg = DistillConfig(rounds=3, steps_per_round=256, num_envs=2, epochs=4, minibatch_size=64, beta=1.0)
    history = distill_worker(config, macro, None, StateKeyPolicy(teacher_net), student, dcfg)
    assert history["env_steps"] == 3 * 256
    assert history["loss"][-1] < 0.5 * history["loss"][0]


def test_distill_needs_a_state_teacher() -> None:
    trainer = HRLTrainer(profile_config("smoke", inputs="vision"))
    with pytest.raises(ValueError, match="inputs='state'"):
        distill_trainer(trainer, "vision+proprio")
    assert np.isfinite(trainer.env_steps)
