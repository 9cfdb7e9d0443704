"""Load and save scene specs as JSON or TOML, with a `schema_version`; round trips are exact.

Floats are written with Python's shortest exact representation, so ``load(save(s)) == s``.
Unknown keys, missing sections and wrong types raise `SpecError` naming the field.
"""

from __future__ import annotations

import json
import os
import tempfile
import tomllib
import types
import typing
from dataclasses import fields, is_dataclass
from pathlib import Path
from typing import Any

import tomli_w

from flatland_tools.spec.scene import SceneSpec, SpecError

SCHEMA_VERSION = 1
FORMATS = ("json", "toml")


def to_dict(spec: SceneSpec) -> dict[str, Any]:
    """A plain dict (lists, floats, strings, bools) with ``schema_version`` first."""
    return {"schema_version": SCHEMA_VERSION, **_dump(spec)}


def _dump(value: Any) -> Any:
    if is_dataclass(value):
        return {f.name: _dump(getattr(value, f.name)) for f in fields(value)}
    if isinstance(value, tuple):
        return [_dump(v) for v in value]
    return value


def from_dict(data: dict[str, Any]) -> SceneSpec:
    """Build a validated `SceneSpec` from `to_dict` output (missing fields take their defaults)."""
    if not isinstance(data, dict):
        raise SpecError(f"a scene must be a mapping, got {type(data).__name__}")
    data = dict(data)
    version = data.pop("schema_version", None)
    if version != SCHEMA_VERSION:
        raise SpecError(f"schema_version must be {SCHEMA_VERSION}, got {version!r}")
    return _load(SceneSpec, data, "")


def _load(cls: type, data: Any, path: str) -> Any:
    if not isinstance(data, dict):
        raise SpecError(f"{path or 'scene'} must be a table/object, got {data!r}")
    hints = typing.get_type_hints(cls)
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise SpecError(f"{path or 'scene'} has unknown field(s) {unknown}; valid fields are {sorted(known)}")
    kwargs = {name: _coerce(hints[name], value, f"{path}.{name}" if path else name) for name, value in data.items()}
    try:
        return cls(**kwargs)
    except TypeError as exc:  # pragma: no cover - defensive; every field has a default
        raise SpecError(f"{path or 'scene'}: {exc}") from exc


def _coerce(hint: Any, value: Any, path: str) -> Any:
    origin = typing.get_origin(hint)
    if is_dataclass(hint):
        return _load(hint, value, path)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise SpecError(f"{path} must be a list, got {value!r}")
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], v, f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise SpecError(f"{path} must have {len(args)} entries, got {len(value)}")
        return tuple(_coerce(a, v, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True)))
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise SpecError(f"{path} must be a number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise SpecError(f"{path} must be an integer, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise SpecError(f"{path} must be true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise SpecError(f"{path} must be a string, got {value!r}")
        return value
    if isinstance(hint, types.UnionType):  # pragma: no cover - no unions in the spec today
        return value
    return value


def dumps(spec: SceneSpec, fmt: str = "json") -> str:
    """The scene as JSON or TOML text."""
    if fmt == "json":
        return json.dumps(to_dict(spec), indent=2) + "\n"
    if fmt == "toml":
        return tomli_w.dumps(to_dict(spec))
    raise ValueError(f"unknown scene format {fmt!r}; valid formats are {list(FORMATS)}")


def loads(text: str, fmt: str = "json") -> SceneSpec:
    """Parse JSON or TOML text into a validated `SceneSpec`."""
    try:
        if fmt == "json":
            data = json.loads(text)
        elif fmt == "toml":
            data = tomllib.loads(text)
        else:
            raise ValueError(f"unknown scene format {fmt!r}; valid formats are {list(FORMATS)}")
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise SpecError(f"scene text is not valid {fmt.upper()}: {exc}") from exc
    return from_dict(data)


def _format_of(path: Path) -> str:
    suffix = path.suffix.lower().lstrip(".")
    if suffix not in FORMATS:
        raise SpecError(f"scene file {str(path)!r} must end in .json or .toml")
    return suffix


def save(spec: SceneSpec, path: str | os.PathLike[str]) -> Path:
    """Write the scene atomically (temporary file + rename); the suffix picks the format."""
    path = Path(path)
    text = dumps(spec, _format_of(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load(path: str | os.PathLike[str]) -> SceneSpec:
    """Read a scene file (.json or .toml); errors name the file and the field."""
    path = Path(path)
    fmt = _format_of(path)
    if not path.is_file():
        raise SpecError(f"scene file {str(path)!r} does not exist")
    try:
        return loads(path.read_text(encoding="utf-8"), fmt)
    except SpecError as exc:
        raise SpecError(f"{path}: {exc}") from exc
