"""Named profiles of `HRLConfig` (``flatland-train --profile``), as field overrides of its defaults.

``smoke`` (seconds; CI), ``quick`` (the pipeline on 2 CPU cores), ``paper`` (the full budget),
``paper_method`` (the paper's own method: pixel workers trained by PPO inside the hierarchy, its
rewards, no masks, the DDQN's greedy sequence; the honest comparison).
"""

from __future__ import annotations

from typing import Any

from flatland_tools.agents.config import HRLConfig, deep_merge

_PPO_8_ENVS = {"num_envs": 8, "num_steps": 128, "minibatch_size": 256, "update_epochs": 4, "anneal_lr": False}
_PIPELINE_DISCOVERY = {
    # discovery settings shared by the quick and paper profiles: deeper manager episodes, more chunks for a
    # worker that improves, restarts from known nodes, a drag worker per node, fruitless macro-steps hidden
    "max_chunks": 8,
    "max_depth": 8,
    "restart_from_known": 0.8,
    "node_specific_goal_workers": True,
    "try_goal_at_new_nodes": True,
    "promising_retries": 3,
    "search_decisions": 5,
    "mask_fruitless_after": 2,
}

PROFILES: dict[str, dict[str, Any]] = {
    # seconds: CI and the smoke test
    "smoke": {
        "iterations": 6,
        "worker_steps": 1024,
        "worker_max_steps": 60,
        "k_start_states": 3,
        "eval_episodes": 3,
        "ppo": {"num_envs": 4, "num_steps": 64, "minibatch_size": 128, "update_epochs": 2, "anneal_lr": False},
        "ddqn": {"gamma": 0.999, "eps_decay_steps": 4},
        "pipeline": {
            "budget_steps": 200_000,
            "discover_steps": 200_000,
            "polish_rounds": 2,
            "practice_rounds": 1,
            "validate_every": 1,
            "validation_episodes": 3,
            "ways_validated": 2,
            "distill_stages": 2,
            "distill_rounds": 1,
            "distill_steps": 64,
            "distill_final_epochs": 1,
            "distill_own_episodes": 2,
            "distill_buffer": 512,
            "test_episodes": 3,
        },
    },
    # the pipeline on 2 CPU cores (state hierarchy, then pixel students)
    "quick": {
        "iterations": 1500,
        **_PIPELINE_DISCOVERY,
        "frame_stack": 2,  # the pixel students see the last 2 frames (the paper: 4)
        "ppo": {**_PPO_8_ENVS, "learning_rate": 1e-3},
        "ddqn": {"gamma": 0.999, "eps_decay_steps": 800, "eps_end": 0.1},
        "pipeline": {"restart_round": 6, "practice_min_rounds": 10},
    },
    # the full budget
    "paper": {
        "iterations": 6000,
        **_PIPELINE_DISCOVERY,
        "worker_steps": 16384,
        "ppo": {**_PPO_8_ENVS, "learning_rate": 1e-3},
        "ddqn": {"gamma": 0.999, "eps_decay_steps": 3200, "eps_end": 0.1},
        "pipeline": {
            "budget_steps": 60_000_000,
            "discover_steps": 40_000_000,
            "polish_rounds": 200,
            "practice_rounds": 60,
            "distill_stages": 5,
            "distill_final_epochs": 10,
            "restart_round": 6,
        },
    },
    # the paper's method, measured the same way: pixel PPO workers in the hierarchy, its rewards,
    # no masks, the DDQN's greedy sequence; 600 decisions as in the paper
    "paper_method": {
        "iterations": 600,
        "worker_steps": 8192,
        "mask_macro_steps": False,
        "mask_uncarried_pairs": False,
        "plan": "greedy",
        "goal_approach_scale": 0.0,
        "progress_scale": 0.0,
        "decision_cost": 0.0,
        "restart_from_known": 0.0,
        "ppo": _PPO_8_ENVS,
        "ddqn": {"gamma": 0.999, "eps_decay_steps": 450},
        "pipeline": {
            "teacher_inputs": "same",
            "stop_at_way_home": False,
            "discover_steps": 10**12,
            "budget_steps": 10**12,
            "polish_rounds": 0,
            "practice_rounds": 0,
        },
    },
}


def profile_config(profile: str, **overrides: Any) -> HRLConfig:
    """The `HRLConfig` of a named profile (see `PROFILES`) with field overrides merged in."""
    if profile not in PROFILES:
        raise ValueError(f"unknown profile {profile!r}; valid profiles are {sorted(PROFILES)}")
    data = deep_merge(HRLConfig().to_dict(), PROFILES[profile])
    return HRLConfig.from_dict(deep_merge(data, overrides))
