"""`HRLConfig`: every number of a run, its `PipelineConfig`, and their validation (the named
profiles that override them are in `flatland_tools.agents.profiles`)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from flatland_tools.agents.devices import check_device_name
from flatland_tools.agents.manager.ddqn import DDQNConfig
from flatland_tools.agents.ppo.train import PPOConfig

PLANS = ("ways_home", "greedy")
INPUTS = ("vision+proprio", "vision", "state")
BACKENDS = ("pymunk", "pybullet")
CAMERAS = ("auto", "schematic", "native")
PIXEL_ONLY_FIELDS = frozenset({"frame_stack", "camera"})
"""`HRLConfig` fields that only pixel workers read (a state-input run ignores them)."""


@dataclass
class PipelineConfig:
    """The stages of ``flatland-train`` after the manager's discovery, and their budgets."""

    teacher_inputs: str = "state"
    """Worker inputs of the hierarchy's own training: ``state`` (then distilled into the run's pixel
    inputs) or ``same`` (the run's inputs, as in the paper: no teacher)."""
    teacher_from: str = ""
    """A finished run directory (same seed and hierarchy settings, any inputs) whose state teacher
    this run reuses instead of training its own: its discover, polish and practice stages (and
    their wall-clock) are taken over, and this run starts at distillation. Empty: train one."""
    budget_steps: int = 5_000_000
    """Env steps the hierarchy's stages (discovery, polish, practice) may use in all; checked after
    every decision and every polish round, so one of those (and `practice_min_rounds`) may pass it."""
    discover_steps: int = 5_000_000
    """Env steps discovery may use at most (what it leaves of `budget_steps` is polish's and
    practice's; discovery ends at the first way home)."""
    stop_at_way_home: bool = True
    """Discovery ends at the first decision that brings the target home (False: it runs all
    `HRLConfig.iterations` decisions, as the paper's training does)."""
    polish_rounds: int = 40
    """Chained polish rounds along the plan at most (each from k fresh training layouts)."""
    practice_rounds: int = 10
    """Practice rounds at most (polish in which every worker along the plan trains a chunk)."""
    practice_min_rounds: int = 0
    """Practice rounds that the env-step budget does not cut short: a run whose discovery and polish
    spent `budget_steps` practises this many rounds all the same (0: the budget ends practice)."""
    validate_every: int = 3
    """Polish or practice rounds between validations (the best validated state is kept)."""
    validation_episodes: int = 50
    """Validation layouts per measurement (`VALIDATION` range)."""
    target_success: float = 0.95
    """A phase ends early once a validation measures at least this success (fraction)."""
    ways_validated: int = 3
    """Ways home (best chained tallies first) measured at each validation; the best is kept."""
    restart_round: int = 0
    """Polish round at whose validation a run whose best validation so far is below
    `restart_below` starts over, once: discovery again with new networks and seed
    ``seed + 1_000_000``, on what is left of `budget_steps`; the attempt that validates
    better becomes the teacher (0: never)."""
    restart_below: float = 0.25
    """Best validation success (fraction) below which `restart_round` starts the run over."""
    distill_stages: int = 4
    """DAgger stages at most; a stage is kept only if validation improves, else distillation ends."""
    distill_rounds: int = 8
    """DAgger rounds per stage and macro-step."""
    distill_steps: int = 2048
    """Student-driven env steps labelled per round and macro-step."""
    distill_epochs: int = 6
    """Training after each DAgger round, in units of one round's labels (samples drawn from all kept data)."""
    distill_final_epochs: int = 6
    """Passes over all labelled data after a stage's last round (learning rate falling to 0)."""
    distill_stop_success: float = 0.95
    """A macro-step's DAgger rounds end once two rounds in a row after the first, the student acting
    alone, succeeded at least this often (fraction of episodes; above 1: never)."""
    distill_own_episodes: int = 100
    """From the second stage on: training layouts on which the students run their own sequence;
    the states they reach join the teacher's start states."""
    distill_buffer: int = 24_000
    """Labelled samples kept per macro-step (about 85 KB each for 4 stacked 84x84 frames)."""
    distill_processes: int = 1
    """Macro-steps distilled at once, one process each (one per spare CPU core)."""
    test_episodes: int = 100
    """Test layouts (`TEST` range) of the final evaluation."""


@dataclass
class HRLConfig:
    """Everything a run needs; every number is a field (saved as ``config.json`` in the run)."""

    scene: str = "paper_t_tool"
    """Preset name or path of a .json/.toml scene file."""
    backend: str = "pymunk"
    """Physics engine: ``pymunk`` (2D) or ``pybullet`` (3D)."""
    inputs: str = "vision+proprio"
    """Observations of the final workers: ``vision+proprio``, ``vision`` or ``state``."""
    camera: str = "auto"
    """What draws the pixel workers' images: ``schematic`` (the 2D renderer, either backend),
    ``native`` (the engine's own camera, pybullet only) or ``auto`` (native on pybullet, else schematic)."""
    seed: int = 0
    """Seed of every generator of the run (layouts drawn from the training range)."""
    iterations: int = 200
    """Manager decisions of the discovery stage at most (each trains and/or runs one worker)."""
    worker_steps: int = 8192
    """PPO env steps per training chunk."""
    max_chunks: int = 1
    """Training chunks a decision may spend on its worker: training goes on while the worker's mean
    training return or success keeps rising (and is below `success_threshold`), stops after two
    chunks without a rise. 1 = the paper's fixed budget per decision."""
    worker_max_steps: int = 300
    """Step cap of one sub-task episode (control steps of 0.1 s)."""
    k_start_states: int = 5
    """Worker runs per decision (the paper's k), each from a saved start state of the node."""
    pool_size: int = 40
    """Start states kept per node (the latest successful end states of the macro-steps into it)."""
    success_threshold: float = 0.6
    """Fraction of the k worker runs that must succeed for the manager to move to the new node."""
    max_depth: int = 6
    """Macro-steps per manager episode."""
    novelty_scale: float = 1.0
    """Manager reward for reaching an abstract state (see `novelty_mode`)."""
    novelty_mode: str = "first_visit"
    """``first_visit`` (the paper's "new state" reward) or ``inverse_sqrt`` (1/sqrt(visits))."""
    goal_reward: float = 10.0
    """Manager reward for bringing the target home."""
    mask_macro_steps: bool = True
    """Hide the macro-steps that cannot change the abstract state at a node (`agents/manager/masks.py`)."""
    mask_uncarried_pairs: bool = True
    """Also hide pairs of two points that no arm carries (two loose tools)."""
    mask_fruitless_after: int = 0
    """Decisions at a node in which every run of a macro-step failed, after which the manager no
    longer picks that macro-step there, unless one of its runs there ever succeeded (0: never)."""
    skip_training_above: float = 0.8
    """An existing worker is first run k times at the node; if it succeeds at least this often it
    is not trained there."""
    node_specific_goal_workers: bool = False
    """One target-to-goal worker per abstract state (the tool built there) instead of one for all."""
    try_goal_at_new_nodes: bool = False
    """The first decision at a node where target-to-goal is allowed and untried is that macro-step."""
    promising_retries: int = 0
    """Extra train-and-run rounds, within one decision, for a worker that shows promise (some
    success in its runs or last chunk) but stays below `success_threshold`."""
    plan: str = "ways_home"
    """The sequence polished, validated and evaluated: ``ways_home`` (the way home, among those
    found, that validates best) or ``greedy`` (the DDQN's greedy sequence)."""
    search_decisions: int = 0
    """Manager decisions (exploring) after a polish round that brought fewer than
    `success_threshold` of its layouts home: they can find other ways home."""
    overlap_worker_rollouts: bool = False
    """Train workers with `OverlappedPPO` (a second process steps the envs; pays off for pixel
    workers only, see ``benchmarks/worker_chunks.py``)."""
    goal_approach_scale: float = 5.0
    """Worker reward per metre the nearest tool magnet gains on the target in the target-to-goal
    macro-step (0 = the paper's reward, which pays only once the target moves)."""
    progress_scale: float = 2.0
    """Manager bonus per unit rise of a worker's competence at a node (0 = none, as in the paper)."""
    decision_cost: float = 0.1
    """Manager reward subtracted for every decision (0 = none, as in the paper)."""
    restart_from_known: float = 0.5
    """Probability that a manager episode starts at a discovered node instead of the initial one."""
    frame_stack: int = 4
    """Image frames a pixel worker sees at once (the paper: 4)."""
    eval_episodes: int = 100
    """Default episodes of ``flatland-eval`` for this run."""
    torch_threads: int = 1
    """torch threads while training (one is fastest on a shared 2-core machine)."""
    device: str = "auto"
    """Where the networks train and act (workers, manager, distillation's students): ``auto`` (a GPU
    when torch sees one, else the CPU), ``cpu``, ``cuda`` or ``cuda:N``; resolved when a run is built."""
    ppo: PPOConfig = field(default_factory=lambda: PPOConfig(anneal_lr=False, ent_coef=0.0))
    ddqn: DDQNConfig = field(default_factory=lambda: DDQNConfig(gamma=0.999, eps_decay_steps=150))
    pipeline: PipelineConfig = field(default_factory=PipelineConfig)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> HRLConfig:
        """The config of a ``to_dict()``-shaped dict; ``ValueError`` naming the field for unknown fields,
        wrong types or values out of range."""
        if not isinstance(data, dict):
            raise ValueError(f"a config must be a JSON object of fields, not {type(data).__name__}")
        data = dict(data)
        nested = {
            "ppo": (PPOConfig, data.pop("ppo", {})),
            "ddqn": (DDQNConfig, data.pop("ddqn", {})),
            "pipeline": (PipelineConfig, data.pop("pipeline", {})),
        }
        _check_fields(cls, data, "")
        built: dict[str, Any] = {}
        for name, (kind, values) in nested.items():
            if not isinstance(values, dict):
                raise ValueError(f"config field {name!r} must be an object of fields, not {type(values).__name__}")
            values = dict(values)
            if name == "ddqn" and isinstance(values.get("adam_betas"), list):
                values["adam_betas"] = tuple(values["adam_betas"])
            _check_fields(kind, values, f"{name}.")
            built[name] = kind(**values)
        config = cls(**data, **built)
        config.check()
        return config

    def check(self) -> None:
        """``ValueError`` naming the first field whose value is out of range."""
        _one_of("scene", self.scene, None)
        _one_of("backend", self.backend, BACKENDS)
        _one_of("inputs", self.inputs, INPUTS)
        _one_of("camera", self.camera, CAMERAS)
        if self.camera == "native" and self.backend != "pybullet":
            raise ValueError(f"config field 'camera' is 'native', which needs backend 'pybullet', got {self.backend!r}")
        _one_of("plan", self.plan, PLANS)
        check_device_name(self.device, "config field 'device'")
        _one_of("novelty_mode", self.novelty_mode, ("first_visit", "inverse_sqrt"))
        _one_of("pipeline.teacher_inputs", self.pipeline.teacher_inputs, ("state", "same"))
        for name, low in (
            ("seed", 0),
            ("iterations", 0),
            ("worker_steps", 1),
            ("max_chunks", 1),
            ("worker_max_steps", 1),
            ("k_start_states", 1),
            ("pool_size", 1),
            ("max_depth", 1),
            ("promising_retries", 0),
            ("search_decisions", 0),
            ("frame_stack", 1),
            ("eval_episodes", 1),
            ("torch_threads", 1),
            ("mask_fruitless_after", 0),
            ("pipeline.budget_steps", 0),
            ("pipeline.discover_steps", 0),
            ("pipeline.polish_rounds", 0),
            ("pipeline.practice_rounds", 0),
            ("pipeline.practice_min_rounds", 0),
            ("pipeline.validate_every", 1),
            ("pipeline.validation_episodes", 1),
            ("pipeline.ways_validated", 1),
            ("pipeline.restart_round", 0),
            ("pipeline.distill_stages", 1),
            ("pipeline.distill_rounds", 1),
            ("pipeline.distill_steps", 8),
            ("pipeline.distill_epochs", 1),
            ("pipeline.distill_final_epochs", 0),
            ("pipeline.distill_own_episodes", 0),
            ("pipeline.distill_buffer", 1),
            ("pipeline.distill_processes", 1),
            ("pipeline.test_episodes", 1),
            ("ppo.num_envs", 1),
            ("ppo.num_steps", 1),
            ("ppo.minibatch_size", 1),
            ("ppo.update_epochs", 1),
            ("ddqn.buffer_size", 1),
            ("ddqn.batch_size", 1),
            ("ddqn.eps_decay_steps", 1),
            ("ddqn.hidden", 1),
        ):
            _at_least(name, self._get(name), low)
        for name in (
            "success_threshold",
            "skip_training_above",
            "restart_from_known",
            "pipeline.target_success",
            "pipeline.restart_below",
        ):
            _fraction(name, self._get(name))
        _finite("pipeline.distill_stop_success", self.pipeline.distill_stop_success, nonnegative=True)
        for name in ("novelty_scale", "goal_reward", "goal_approach_scale", "progress_scale", "decision_cost"):
            _finite(name, self._get(name), nonnegative=True)
        for name in ("ppo.learning_rate", "ddqn.learning_rate"):
            _finite(name, self._get(name), positive=True)
        for name in ("ppo.gamma", "ppo.gae_lambda", "ddqn.gamma"):
            _fraction(name, self._get(name))

    def image_camera(self) -> str:
        """The camera the pixel workers were trained on: `camera` with ``auto`` resolved."""
        if self.camera != "auto":
            return self.camera
        return "native" if self.backend == "pybullet" else "schematic"

    def _get(self, dotted: str) -> Any:
        value: Any = self
        for part in dotted.split("."):
            value = getattr(value, part)
        return value


def _check_fields(kind: type, data: dict[str, Any], prefix: str) -> None:
    """``ValueError`` for a key of `data` that is not a field of dataclass `kind`, or a value whose
    type does not match the field's default (bools are not numbers, ints are floats)."""
    known = {f.name: f for f in fields(kind)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        valid = ", ".join(sorted(known))
        raise ValueError(f"unknown config field(s) {[prefix + u for u in unknown]}; valid fields: {valid}")
    defaults = kind()
    for name, value in data.items():
        expected = getattr(defaults, name)
        if value is None and "None" in str(known[name].type):
            continue
        if expected is None:
            expected = 0.0  # the optional numbers (e.g. ppo.target_kl) are numbers when given
        if not _same_kind(expected, value):
            raise ValueError(
                f"config field {prefix + name!r} must be {_kind_name(expected)}, got {value!r} ({type(value).__name__})"
            )


def _same_kind(expected: Any, value: Any) -> bool:
    if isinstance(expected, bool):
        return isinstance(value, bool)
    if isinstance(value, bool):
        return False
    if isinstance(expected, int):
        return isinstance(value, int)
    if isinstance(expected, float):
        return isinstance(value, int | float)
    if isinstance(expected, tuple):
        return isinstance(value, tuple | list) and all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value
        )
    return isinstance(value, type(expected))


def _kind_name(expected: Any) -> str:
    if isinstance(expected, bool):
        return "true or false"
    if isinstance(expected, int):
        return "an integer"
    if isinstance(expected, float):
        return "a number"
    if isinstance(expected, str):
        return "a string"
    return type(expected).__name__


def _one_of(name: str, value: str, valid: tuple[str, ...] | None) -> None:
    if not isinstance(value, str) or not value or (valid is not None and value not in valid):
        allowed = f"one of {list(valid)}" if valid else "a non-empty string"
        raise ValueError(f"config field {name!r} must be {allowed}, got {value!r}")


def _at_least(name: str, value: int, low: int) -> None:
    if value < low:
        raise ValueError(f"config field {name!r} must be at least {low}, got {value}")


def _fraction(name: str, value: float) -> None:
    if not (math.isfinite(value) and 0.0 <= value <= 1.0):
        raise ValueError(f"config field {name!r} must be between 0 and 1, got {value}")


def _finite(name: str, value: float, nonnegative: bool = False, positive: bool = False) -> None:
    if not math.isfinite(value) or (nonnegative and value < 0) or (positive and value <= 0):
        what = "a positive" if positive else "a non-negative" if nonnegative else "a finite"
        raise ValueError(f"config field {name!r} must be {what} finite number, got {value}")


def deep_merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    """`base` with `extra`'s keys merged in, nested dicts key by key."""
    out = dict(base)
    for key, value in extra.items():
        out[key] = deep_merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out
