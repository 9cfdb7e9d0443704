"""What every ``flatland-train`` path shares: the flag choices, exit-2 errors, and config resolution."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, NoReturn

BACKENDS = ("pymunk", "pybullet")
INPUTS = ("vision+proprio", "vision", "state")
PROFILES = ("smoke", "quick", "paper")
DEFAULTS = {"backend": "pymunk", "inputs": "vision+proprio", "scene": "paper_t_tool", "seed": 0, "profile": "quick"}
"""Defaults of the flags that default to None, so that an explicitly passed value can be told apart."""
SETTINGS = ("backend", "inputs", "scene", "seed")
"""Run settings a flag sets; with --resume or --init-from, an explicit one is checked or applied."""


def fail(message: str) -> NoReturn:
    """Print ``error: message`` to stderr and exit with code 2."""
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(2)


def explicit_settings(args: argparse.Namespace) -> dict[str, Any]:
    """The `SETTINGS` passed on the command line (flags left at None are not)."""
    return {k: getattr(args, k) for k in SETTINGS if getattr(args, k) is not None}


def setting(args: argparse.Namespace, name: str) -> Any:
    value = getattr(args, name)
    return DEFAULTS[name] if value is None else value


def default_out(args: argparse.Namespace) -> Path:
    inputs = setting(args, "inputs").replace("+", "_")
    return Path("runs") / f"{setting(args, 'profile')}-{inputs}-s{setting(args, 'seed')}"


def config_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The JSON object of --config (empty without it); exit 2 if it is missing or not valid JSON."""
    if args.config is None:
        return {}
    if not args.config.is_file():
        fail(f"--config {args.config} does not exist")
    try:
        overrides = json.loads(args.config.read_text())
    except json.JSONDecodeError as exc:
        fail(f"--config {args.config} is not valid JSON: {exc}")
    if not isinstance(overrides, dict):
        fail(f"--config {args.config} must hold a JSON object of HRLConfig fields, not {type(overrides).__name__}")
    return overrides


def flag_overrides(args: argparse.Namespace, settings: dict[str, Any]) -> dict[str, Any]:
    out = {**settings, "torch_threads": args.threads}
    if args.iterations is not None:
        out["iterations"] = args.iterations
    return out


def resolve_config(args: argparse.Namespace) -> Any:
    """A new run's `HRLConfig`: the profile, then --config, then the flags (defaults filled in)."""
    from flatland_tools.agents.hrl import profile_config

    settings = {k: setting(args, k) for k in SETTINGS}
    try:
        return profile_config(setting(args, "profile"), **config_overrides(args), **flag_overrides(args, settings))
    except (TypeError, ValueError) as exc:
        fail(str(exc))
