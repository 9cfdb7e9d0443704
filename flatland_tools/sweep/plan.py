"""The trials of a sweep, from its flags, checked before anything is created (no Ray here).

A *setting* is one combination of ``--grid`` values; a *trial* is one (setting, seed) and runs
``flatland-train`` in ``SWEEP_DIR/trials/<trial>``. Every setting's config is built as an
`HRLConfig` before the sweep starts, so a bad key or value stops it with exit code 2.
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import re
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from flatland_tools.cli.common import check_scene, config_overrides, fail

FORMAT = "flatland-sweep/1"
MANIFEST = "sweep.json"
TRAIN_CODE = (
    "import sys; from flatland_tools.agents.processes import exit_with_parent; exit_with_parent(int(sys.argv[1])); "
    "from flatland_tools.cli import train_main; train_main(sys.argv[2:])"
)
"""``python -c`` code of ``flatland-train`` that ends with the process that started it (pid as the
first argument); the node's own Python runs it, so no console script is needed."""
FLAG_FIELDS = {"inputs": "--inputs", "backend": "--backend", "scene": "--scene", "pipeline.budget_steps": "--budget"}
"""Config fields that a sweep flag sets for every trial: a grid over one of them conflicts with the flag."""
MAX_NAME = 120
RUN_MARKERS = ("stage.json", "checkpoints/last.pt", "flat_summary.json", "scene.json")
"""Files that only a flatland-train run directory holds (``.lock`` is not one: pytest makes them too)."""


@dataclass(frozen=True)
class Setting:
    """One combination of grid values: ``label`` names it (``default`` without a grid)."""

    label: str
    values: dict[str, Any] = field(default_factory=dict)
    """Dotted config key -> value, e.g. ``{"pipeline.polish_rounds": 20}``."""

    def overrides(self) -> dict[str, Any]:
        """The values as nested config fields: ``{"pipeline": {"polish_rounds": 20}}``."""
        from flatland_tools.agents.config import deep_merge

        out: dict[str, Any] = {}
        for key, value in self.values.items():
            nested: Any = value
            for part in reversed(key.split(".")):
                nested = {part: nested}
            out = deep_merge(out, nested)
        return out


@dataclass(frozen=True)
class TrialSpec:
    """One trial: its name, seed, setting and the ``flatland-train`` arguments of a new run."""

    name: str
    seed: int
    setting: str
    run_dir: str
    """Absolute path of the trial's run directory."""
    train_args: list[str]
    """``flatland-train`` arguments that start the run (``--resume --out RUN_DIR`` continues it)."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrialSpec:
        return cls(**data)


@dataclass
class SweepPlan:
    """Everything the sweep will do, checked: its directory, settings and trials."""

    sweep_dir: Path
    settings: list[Setting]
    setting_fields: dict[str, dict[str, Any]]
    """Setting label -> the config fields given to its trials (``--config`` merged with the grid)."""
    trials: list[TrialSpec]
    test_episodes: int
    """The largest ``pipeline.test_episodes`` of the settings (the trials' own evaluation)."""

    def manifest(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "settings": self.setting_fields,
            "trials": [t.to_dict() for t in self.trials],
        }


# -- flags --------------------------------------------------------------------------------------


def parse_seeds(text: str) -> list[int]:
    """``0-4`` -> [0..4], ``0,3,7`` -> [0, 3, 7] (ranges and lists combine: ``0-2,9``); exit 2 on
    anything else, a negative seed, an empty or reversed range, or a repeated seed."""
    seeds: list[int] = []
    for part in text.split(","):
        match = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if match is None:
            fail(f"--seeds {text!r}: expected seeds such as 0-4, 0,3,7 or 0-2,9 (non-negative integers)")
        low = int(match.group(1))
        high = int(match.group(2)) if match.group(2) is not None else low
        if high < low:
            fail(f"--seeds {text!r}: the range {low}-{high} is empty (write the smaller seed first)")
        if high - low >= 10_000:
            fail(f"--seeds {text!r}: {high - low + 1} seeds is more than a sweep of runs can hold (at most 10000)")
        seeds.extend(range(low, high + 1))
    repeated = sorted({s for s in seeds if seeds.count(s) > 1})
    if repeated:
        fail(f"--seeds {text!r} names seed(s) {repeated} more than once")
    return seeds


def parse_value(token: str) -> Any:
    """A grid value: a JSON number, ``true``/``false``/``null`` or a quoted string; else the text."""
    try:
        value = json.loads(token)
    except ValueError:
        return token
    return value if not isinstance(value, list | dict) else token


def parse_grid(items: list[str]) -> list[tuple[str, list[tuple[str, Any]]]]:
    """``["KEY=V1,V2", ...]`` -> [(key, [(text, value), ...]), ...]; exit 2 on a malformed item, a
    repeated key or value, or a key the sweep sets by other means (``seed``: use --seeds)."""
    grid: list[tuple[str, list[tuple[str, Any]]]] = []
    for item in items:
        key, sep, values = item.partition("=")
        key = key.strip()
        if not sep or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*", key):
            fail(f"--grid {item!r}: expected KEY=V1,V2 with a config field as KEY, e.g. pipeline.polish_rounds=20,40")
        if key == "seed":
            fail("--grid seed=...: the seeds of a sweep are given with --seeds, e.g. --seeds 0-4")
        if key in {k for k, _ in grid}:
            fail(f"--grid {key} is given twice; list all its values in one --grid {key}=V1,V2")
        tokens = [t.strip() for t in values.split(",")]
        if not values.strip() or any(not t for t in tokens):
            fail(f"--grid {item!r}: every value must be non-empty, e.g. {key}=20,40")
        parsed = [(t, parse_value(t)) for t in tokens]
        shown = [json.dumps(v, sort_keys=True) for _, v in parsed]
        if len(set(shown)) < len(shown):
            fail(f"--grid {item!r} lists a value more than once")
        grid.append((key, parsed))
    return grid


def settings_of(grid: list[tuple[str, list[tuple[str, Any]]]]) -> list[Setting]:
    """Every combination of the grid's values (the first key varies slowest); one ``default``
    setting without a grid."""
    if not grid:
        return [Setting("default")]
    keys = [k for k, _ in grid]
    short = [k.rsplit(".", 1)[-1] for k in keys]
    shown = short if len(set(short)) == len(short) else keys
    settings = []
    for combo in itertools.product(*(values for _, values in grid)):
        label = ",".join(f"{name}={text}" for name, (text, _) in zip(shown, combo, strict=True))
        settings.append(Setting(_safe(label), {k: v for k, (_, v) in zip(keys, combo, strict=True)}))
    labels = [s.label for s in settings]
    if len(set(labels)) < len(labels):
        fail("--grid values give two settings the same name; write each value differently")
    return settings


def _safe(label: str) -> str:
    """`label` as a folder name: characters other than letters, digits and ``._=,+-`` become ``_``;
    a long one is cut and keeps a digest, so that names stay unique."""
    safe = re.sub(r"[^A-Za-z0-9._=,+-]", "_", label)
    if len(safe) > MAX_NAME:
        safe = safe[: MAX_NAME - 9] + "~" + hashlib.sha256(label.encode()).hexdigest()[:8]
    return safe


def trial_name(setting: Setting, seed: int) -> str:
    return f"s{seed}" if setting.label == "default" else f"{setting.label}-s{seed}"


# -- the plan -----------------------------------------------------------------------------------


def plan_sweep(args: argparse.Namespace) -> SweepPlan:
    """The checked plan of the sweep `args` asks for, or exit 2 with one ``error:`` line; creates
    nothing."""
    from flatland_tools.agents.config import deep_merge
    from flatland_tools.agents.profiles import profile_config

    if args.cpus_per_trial < 1:
        fail(f"--cpus-per-trial must be at least 1, got {args.cpus_per_trial}")
    if args.max_failures < 0:
        fail(f"--max-failures must be 0 or more, got {args.max_failures}")
    if args.eval_episodes is not None and args.eval_episodes < 1:
        fail(f"--eval-episodes must be at least 1, got {args.eval_episodes}")
    if not args.report_every > 0:
        fail(f"--report-every must be a positive number of seconds, got {args.report_every}")
    sweep_dir = check_out(args.out)
    seeds = parse_seeds(args.seeds)
    grid = parse_grid(args.grid)
    flags = {"inputs": args.inputs, "backend": args.backend, "scene": _scene_flag(args.scene)}
    flags = {k: v for k, v in flags.items() if v is not None}
    if args.budget is not None:
        flags["pipeline"] = {"budget_steps": args.budget}
    for key, _ in grid:
        flag = FLAG_FIELDS.get(key)
        if flag is not None and (key in flags or (flag == "--budget" and args.budget is not None)):
            fail(f"--grid {key} and {flag} both set {key}; drop one of them")
    user = config_overrides(args)
    for key in ("seed", *(k for k in FLAG_FIELDS if "." not in k and k in flags)):
        if key in user:
            flag = "--seeds" if key == "seed" else f"--{key}"
            fail(f"--config {args.config} sets {key!r}, which this sweep sets with {flag}; drop one of them")
    settings = settings_of(grid)
    fields: dict[str, dict[str, Any]] = {}
    test_episodes, scenes = 1, set()
    for setting in settings:
        fields[setting.label] = deep_merge(user, setting.overrides())
        try:
            config = profile_config(args.profile, **deep_merge(fields[setting.label], {**flags, "seed": seeds[0]}))
        except (TypeError, ValueError) as exc:
            shown = " ".join(f"{k}={json.dumps(v)}" for k, v in setting.values.items())
            where = f"--grid setting {shown}" if setting.values else f"--config {args.config}"
            fail(f"{where}: {exc}")
        test_episodes = max(test_episodes, config.pipeline.test_episodes)
        scenes.add(config.scene)
    for scene in sorted(scenes):
        check_scene(scene)
    trials = [_trial(sweep_dir, setting, seed, args, flags) for setting in settings for seed in seeds]
    plan = SweepPlan(sweep_dir, settings, fields, trials, test_episodes)
    _check_same_sweep(plan)
    return plan


def _scene_flag(scene: str | None) -> str | None:
    """A scene file as an absolute path (trials run elsewhere); a preset name as it is."""
    if scene is not None and Path(scene).is_file():
        return str(Path(scene).resolve())
    return scene


def _trial(sweep_dir: Path, setting: Setting, seed: int, args: argparse.Namespace, flags: dict[str, Any]) -> TrialSpec:
    name = trial_name(setting, seed)
    run_dir = sweep_dir / "trials" / name
    argv = ["--profile", args.profile, "--seed", str(seed), "--out", str(run_dir)]
    argv += ["--config", str(sweep_dir / "settings" / f"{setting.label}.json")]
    for key in ("inputs", "backend", "scene"):
        if key in flags:
            argv += [f"--{key}", str(flags[key])]
    if args.budget is not None:
        argv += ["--budget", str(args.budget)]
    return TrialSpec(name, seed, setting.label, str(run_dir), argv)


def check_out(out: Path) -> Path:
    """`out` made absolute; exit 2 if it lies in a run directory, is a file, or is a non-empty
    folder that is not a sweep."""
    path = out.expanduser().resolve()
    for folder in (path, *path.parents):
        if any((folder / marker).exists() for marker in RUN_MARKERS):
            fail(f"--out {out} is inside the run directory {folder}; a sweep holds run directories, not the reverse")
    if path.exists() and not path.is_dir():
        fail(f"--out {out} is a file; give a folder for the sweep")
    if path.is_dir() and any(path.iterdir()) and not (path / MANIFEST).is_file():
        fail(f"--out {out} is a non-empty folder without {MANIFEST}: not a sweep; choose a new or empty folder")
    return path


def _check_same_sweep(plan: SweepPlan) -> None:
    """Exit 2 if ``SWEEP_DIR`` holds a sweep of other trials (re-running resumes only the same one)."""
    path = plan.sweep_dir / MANIFEST
    if not path.is_file():
        return
    try:
        recorded = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        fail(f"{path} is damaged ({exc}); choose another --out")
    if recorded != json.loads(json.dumps(plan.manifest())):
        before = {t["name"] for t in recorded.get("trials", [])} if isinstance(recorded, dict) else set()
        now = {t.name for t in plan.trials}
        diff = f"trials {sorted(before ^ now)[:6]} differ" if before != now else "the trials' settings differ"
        fail(
            f"--out {plan.sweep_dir} holds another sweep ({diff}); re-run its own command to resume it, "
            "or choose another --out"
        )


def write_plan(plan: SweepPlan) -> None:
    """Create ``SWEEP_DIR``: the manifest, each setting's config file, the folders and the
    TensorBoard links (``tensorboard/<trial>`` -> ``trials/<trial>/tensorboard``)."""
    from flatland_tools import runs

    root = plan.sweep_dir
    for sub in ("trials", "attempts", "logs", "tensorboard", "settings"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    for label, fields in plan.setting_fields.items():
        runs.write_json(root / "settings" / f"{label}.json", fields)
    for trial in plan.trials:
        link = root / "tensorboard" / trial.name
        if not link.is_symlink() and not link.exists():
            link.symlink_to(Path("..") / "trials" / trial.name / "tensorboard", target_is_directory=True)
    if not (root / MANIFEST).is_file():
        runs.write_json(root / MANIFEST, plan.manifest())


def train_command(trial: TrialSpec, resume: bool, parent_pid: int) -> list[str]:
    """The ``flatland-train`` process of `trial` (a new run, or ``--resume`` of its run directory),
    killed by the kernel when the thread of `parent_pid` that starts it ends."""
    args = ["--resume", "--out", trial.run_dir] if resume else trial.train_args
    return [sys.executable, "-c", TRAIN_CODE, str(parent_pid), *args]
