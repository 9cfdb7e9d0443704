"""What every ``flatland-train`` path shares: the flag choices, exit-2 errors, and config resolution."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

if TYPE_CHECKING:
    from flatland_tools.agents.config import HRLConfig

BACKENDS = ("pymunk", "pybullet")
INPUTS = ("vision+proprio", "vision", "state")
PROFILES = ("smoke", "quick", "paper", "paper_method")
DEFAULTS = {"backend": "pymunk", "inputs": "vision+proprio", "scene": "paper_t_tool", "seed": 0, "profile": "quick"}
"""Defaults of the flags that default to None, so that an explicitly passed value can be told apart."""
SETTINGS = ("backend", "inputs", "scene", "seed")
"""Run settings a flag sets (and ``--config`` may set too); with --resume, an explicit one is checked."""
MAX_CONFIG_BYTES = 1_000_000


def fail(message: str) -> NoReturn:
    """Print ``error: message`` (one line, at most 500 characters) to stderr and exit with code 2."""
    text = " ".join(str(message).split())
    print(f"error: {text[:500]}", file=sys.stderr)
    raise SystemExit(2)


def explicit_settings(args: argparse.Namespace) -> dict[str, Any]:
    """The `SETTINGS` passed on the command line (flags left at None are not)."""
    return {k: getattr(args, k) for k in SETTINGS if getattr(args, k) is not None}


def setting(args: argparse.Namespace, name: str) -> Any:
    value = getattr(args, name)
    return DEFAULTS[name] if value is None else value


def default_out(args: argparse.Namespace, config: HRLConfig | None = None) -> Path:
    """``runs/<profile>-<inputs>-s<seed>`` (the config's inputs and seed, if given)."""
    inputs = (config.inputs if config is not None else setting(args, "inputs")).replace("+", "_")
    seed = config.seed if config is not None else setting(args, "seed")
    return Path("runs") / f"{setting(args, 'profile')}-{inputs}-s{seed}"


def config_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The JSON object of --config (empty without it); exit 2 naming the file if it is missing,
    too large, not UTF-8 or not a JSON object."""
    if args.config is None:
        return {}
    path: Path = args.config
    if not path.is_file():
        fail(f"--config {path} does not exist (pass the path of a JSON file of config fields)")
    if path.stat().st_size > MAX_CONFIG_BYTES:
        fail(f"--config {path} is larger than {MAX_CONFIG_BYTES} bytes; a config file holds a few fields")
    try:
        overrides = json.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError:
        fail(f"--config {path} is not UTF-8 text")
    except (json.JSONDecodeError, RecursionError, ValueError) as exc:
        fail(f"--config {path} is not valid JSON: {str(exc)[:200]}")
    if not isinstance(overrides, dict):
        fail(f"--config {path} must hold a JSON object of config fields, not {type(overrides).__name__}")
    return overrides


def flag_overrides(args: argparse.Namespace, settings: dict[str, Any]) -> dict[str, Any]:
    """Config fields the flags set: the explicit `settings`, ``--budget`` and ``--device``."""
    out: dict[str, Any] = dict(settings)
    if args.budget is not None:
        out["pipeline"] = {"budget_steps": args.budget}
    if getattr(args, "device", None) is not None:
        out["device"] = args.device
    return out


def check_device(config: HRLConfig) -> None:
    """Exit 2 (one ``error:`` line) unless this machine has the device `config` asks for."""
    from flatland_tools.agents.devices import resolve_device

    try:
        resolve_device(config.device)
    except ValueError as exc:
        fail(f"{exc}; pass --device auto or --device cpu")


def resolve_config(args: argparse.Namespace) -> HRLConfig:
    """A new run's `HRLConfig`: the profile's, then --config's fields, then the flags; exit 2 naming
    the field on an unknown field or a value out of range."""
    from flatland_tools.agents.config import deep_merge
    from flatland_tools.agents.profiles import profile_config

    overrides = deep_merge(config_overrides(args), flag_overrides(args, explicit_settings(args)))
    try:
        return profile_config(setting(args, "profile"), **overrides)
    except (TypeError, ValueError) as exc:
        fail(f"{'--config ' + str(args.config) + ': ' if args.config else ''}{exc}")


def check_scene(scene: str) -> None:
    """Exit 2 with the spec's message unless `scene` names a preset or a valid scene file."""
    from flatland_tools.spec import resolve_scene

    try:
        resolve_scene(scene)
    except (ValueError, TypeError, KeyError, OSError) as exc:
        fail(f"scene {scene!r}: {exc}")
