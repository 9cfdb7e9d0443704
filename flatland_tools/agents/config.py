"""`HRLConfig`: every number of a hierarchical run, and the named profiles (smoke, quick, paper)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any

from flatland_tools.agents.ddqn import DDQNConfig
from flatland_tools.agents.ppo import PPOConfig


@dataclass
class HRLConfig:
    """Everything a run needs; every number is a field (saved as ``config.json`` in the run)."""

    scene: str = "paper_t_tool"
    backend: str = "pymunk"
    inputs: str = "vision+proprio"
    seed: int = 0
    iterations: int = 200
    """Manager decisions (each trains and runs one worker)."""
    worker_steps: int = 8192
    """PPO environment steps per training chunk."""
    max_chunks: int = 1
    """Training chunks a decision may spend on its worker: training goes on while the worker's mean
    training return keeps rising (and it has not reached `success_threshold`), stops after two
    chunks without a rise. 1 = the paper's fixed budget per decision."""
    worker_max_steps: int = 300
    """Step cap of one sub-task episode (control steps of 0.1 s)."""
    k_start_states: int = 5
    pool_size: int = 40
    """Start states kept per node (the latest successful end states of the macro-steps into it)."""
    success_threshold: float = 0.6
    """Fraction of the k worker runs that must succeed for the manager to move to the new node."""
    max_depth: int = 6
    """Macro-steps per manager episode."""
    novelty_scale: float = 1.0
    novelty_mode: str = "first_visit"
    """``first_visit`` (the paper's "new state" reward) or ``inverse_sqrt`` (1/sqrt(visits))."""
    goal_reward: float = 10.0
    mask_macro_steps: bool = True
    """Hide the macro-steps that cannot change anything at a node (see the module docstring)."""
    mask_uncarried_pairs: bool = True
    """Also hide pairs of two points that no arm carries (two loose tools): a worker moves things
    with its arms, so it could only push one loose tool onto another."""
    skip_training_above: float = 0.8
    """An existing worker is first run k times at the node; if it succeeds at least this often it is
    not trained there (its PPO budget goes to the macro-steps still being learned)."""
    node_specific_goal_workers: bool = False
    """One target-to-goal worker per abstract state (the tool built there) instead of one for all:
    dragging with a T and with an L are different skills, and training one network at every node
    would make each tool's practice disturb the others'."""
    warm_start_goal_workers: bool = True
    """With `node_specific_goal_workers`: a new node's target-to-goal worker starts as a copy of the
    most-trained one so far, so what moving a target with a tool has in common can carry over. Not
    shown to help yet: seed 4 found no goal from scratch (371 decisions) nor with it (538)."""
    try_goal_at_new_nodes: bool = False
    """The first decision at a node where the target-to-goal macro-step is allowed and was never
    tried is that macro-step: every tool configuration the agent builds is tested for the task
    once. Without it, the DDQN learns from failed drags elsewhere that dragging is bad and, at
    epsilon 0.1 over ~20 macro-steps, rarely tries it where it would work (seed 2 visited three
    nodes from whose start states the scripted oracle drags 60-70% of the time 4-15 times each
    and never tried the drag there; a fresh drag worker trained from one of them reached 60%
    greedy success after 65k steps). Not shown to help yet: with it, seeds 2 and 3 tried the drag
    at such nodes but found no goal in ~43 min each (the shared drag worker did not learn there)."""
    promising_retries: int = 0
    """A decision whose worker, after training, shows promise (some of its k runs, or some episodes
    of its last training chunk, succeeded) but stays below `success_threshold` trains it again
    (another `max_chunks` round) and reruns it, up to this many more times: a skill that has begun
    to work gets the budget to finish there, instead of waiting for the manager to pick it again
    (a fresh drag worker's training success went 0.01-0.12 over 131k steps at a node where the
    oracle drags 10/10; the run had stopped after 34k). 0 = the paper's one try. With 3 (and the
    rest of ``configs/quick_state_retry.json``) seed 3 found its goal at decision 65; seeds 2 and 4
    found none in ~50 min each."""
    replay_goal_history: bool = False
    """Plan (`HRLTrainer.planned_sequence`, which `--polish`, evaluation and distillation follow) by
    replaying the sequence of macro-steps after which the drag worked most often from a fresh layout
    (`HRLTrainer.goal_history`), instead of the most reliable path through the discovered abstract
    transitions."""
    polish_practice: bool = True
    """During `HRLTrainer.polish`: train every worker along the plan at least one chunk (True), or
    only those that fail there (False: a worker that succeeds at least `skip_training_above` is
    only run). Seed 3's drag worker went from 60-100% to 0% over rounds of practice along its plan."""
    practice_check_runs: int = 0
    """With `polish_practice`: before and after a practice chunk of a worker that already exists,
    run it greedily from (up to) this many of its training start states, the same ones both times;
    if it succeeds less often after, the chunk is undone (network, optimizer and record put back).
    0 = no check. Unchecked practice raised seeds 4 and 5 from 89% and 88% to 96% and 93%, and
    lowered seeds 6, 2 and 7 (82%, 74%, 58% to 61%, 40%, 20%, each through the drag); checked with
    40 runs, seed 2 still fell to 39%, so this check does not catch that decline."""
    polish_chained: bool = False
    """During `HRLTrainer.polish`: run each macro-step of the plan from the end states the previous
    one reached in the same round (fresh layouts at the root), each in turn, as an evaluation does,
    instead of from its node's saved pool; a worker that fails there trains from the chained states
    gathered at its place in the plan over rounds (`HRLTrainer.plan_pools`). Pools fed from pools
    drift to a few layouts along the chain (seed 3's drag node held start states from two layouts),
    so a plan can look reliable in polish and fail when run from fresh layouts (seed 3: 0% over
    100 episodes). A first version trained failing workers from this round's at most k states
    alone (drawn with replacement, so fewer layouts still) and did not close the gap."""
    compare_ways_home: bool = False
    """With `polish_chained` and `replay_goal_history`: the plan is chosen among all the ways home
    found so far (every start-state history after which the drag worked, plus the drag) by how
    often each brought the target home in its latest chained polish rounds from fresh layouts
    (`HRLTrainer.plan_tallies`), not by the drag's tally from saved start states. Polish tries a way
    not yet run chained before one that keeps failing (an optimistic (home + 1) / (runs + 2) score);
    evaluation and distillation follow the best measured one. The first way home found can leave
    the tool where dragging rarely works from fresh layouts (seeds 3 and 5: the scripted oracle
    drags 9/40 and 0/40 from their chained drag start states)."""
    search_decisions: int = 0
    """During chained polish: after a round that brought the target home from fewer than
    `success_threshold` of its layouts, this many of the manager's own decisions (exploring as in
    training), which can find other ways home for `compare_ways_home` to compare. 0 = none."""
    search_keeps_plan_workers: bool = False
    """During those search decisions, the workers the failing round ran are saved before and put
    back after, so that training them at other nodes cannot undo what polish taught them along the
    plan (a worker is shared by every node it runs at; on seed 3 the best way's chained success fell
    from 0.36-1.0 of its layouts to none in the last rounds of a searching polish). Workers of the
    other macro-steps keep what the search taught them. Seed 7, 20 rounds: 55% with it, 35%
    without, but the two searches found different ways home (one run each)."""
    overlap_worker_rollouts: bool = False
    """Train workers with `OverlappedPPO` (a collector process steps the envs while this one
    updates the network: two cores) instead of the synchronous `train_ppo`. Each training chunk
    starts a process, so this pays off for pixel workers, whose chunks take tens of seconds, and
    not for state ones (``benchmarks/worker_chunks.py`` measures both)."""
    goal_approach_scale: float = 5.0
    """Worker reward per metre the nearest tool magnet gains on the target in the target-to-goal
    macro-step (0 = the paper's reward, which pays only once the target moves)."""
    progress_scale: float = 2.0
    """Manager bonus per unit rise of a worker's competence at a node (learning progress); competence
    is the mean over the k runs of 1 for a success, else the fraction of the distance closed."""
    decision_cost: float = 0.1
    """Manager reward paid for every decision: repeated failures and loops look worse than
    untried macro-steps (whose Q-values start near 0), so the manager keeps exploring."""
    restart_from_known: float = 0.5
    """Probability that a manager episode starts at a discovered node (from its saved start states)
    instead of the initial one, picked with weight 1/sqrt(visits) (Go-Explore style)."""
    worker_log_std_init: float = 0.0
    """Initial log standard deviation of a new worker's Gaussian policy (0: std 1, as in CleanRL and
    SB3). Actions are clipped to [-1, 1], so a wide Gaussian acts nearly bang-bang while its mean,
    which the greedy runs use, may be small: a drag worker reached 0.21 training success and 0.00
    greedy after 262k steps. Less noise did not help there: with -0.5, -1.0 or -1.6 the drag never
    succeeded in 262k steps (one run each), so the default stays 0."""
    frame_stack: int = 4
    eval_episodes: int = 100
    torch_threads: int = 1
    """torch threads while training (one is much faster than two on a shared 2-core machine)."""
    ppo: PPOConfig = field(default_factory=lambda: PPOConfig(anneal_lr=False, ent_coef=0.0))
    ddqn: DDQNConfig = field(default_factory=lambda: DDQNConfig(gamma=0.999, eps_decay_steps=150))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> HRLConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown config field(s) {unknown}; valid fields are {sorted(known)}")
        data = dict(data)
        ppo = PPOConfig(**data.pop("ppo", {}))
        ddqn_data = dict(data.pop("ddqn", {}))
        if "adam_betas" in ddqn_data:
            ddqn_data["adam_betas"] = tuple(ddqn_data["adam_betas"])
        return cls(**data, ppo=ppo, ddqn=DDQNConfig(**ddqn_data))


_PPO_8_ENVS = {"num_envs": 8, "num_steps": 128, "minibatch_size": 256, "update_epochs": 4, "anneal_lr": False}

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
    },
    # ~52-70 s a decision with pixels on 2 CPU cores (about 2 hours); 8-20 min with inputs="state"
    "quick": {
        "iterations": 120,
        "worker_steps": 8192,
        "max_chunks": 4,
        "node_specific_goal_workers": True,
        "eval_episodes": 20,
        "ppo": _PPO_8_ENVS,
        "ddqn": {"gamma": 0.999, "eps_decay_steps": 90},
    },
    # the full budget
    "paper": {
        "iterations": 600,
        "worker_steps": 32768,
        "max_chunks": 4,
        "node_specific_goal_workers": True,
        "eval_episodes": 100,
        "ppo": _PPO_8_ENVS,
        "ddqn": {"gamma": 0.999, "eps_decay_steps": 450},
    },
}


def profile_config(profile: str, **overrides: Any) -> HRLConfig:
    """The `HRLConfig` of a named profile (``smoke``, ``quick``, ``paper``) with field overrides."""
    if profile not in PROFILES:
        raise ValueError(f"unknown profile {profile!r}; valid profiles are {sorted(PROFILES)}")
    data = deep_merge(HRLConfig().to_dict(), PROFILES[profile])
    return HRLConfig.from_dict(deep_merge(data, overrides))


def deep_merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in extra.items():
        out[key] = deep_merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out
