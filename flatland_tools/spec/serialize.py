"""Load and save scene specs as JSON or TOML, with a `schema_version`; round trips are exact.

Floats are written with Python's shortest exact representation, so ``load(save(s)) == s``.
Unknown keys, missing sections and wrong types raise `SpecError` naming the field.

Loading fails cleanly on any bytes, always with `SpecError` (one line, at most ``MAX_MESSAGE``
characters, naming the file): files over ``MAX_SCENE_BYTES``, text that is not UTF-8 (binary,
UTF-16), nesting deeper than ``MAX_DEPTH``, duplicate JSON keys and numbers too large for a float.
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

from flatland_tools.spec.errors import SpecError, cap, short, short_path
from flatland_tools.spec.scene import SceneSpec

SCHEMA_VERSION = 1
FORMATS = ("json", "toml")
MAX_SCENE_BYTES = 1_000_000
"""Largest scene file or text, bytes (a scene is a few kilobytes)."""
MAX_DEPTH = 16
"""Deepest nesting of tables/lists in a scene (a scene needs 4)."""
_BOMS = {  # longest first: UTF-32's little-endian mark starts with UTF-16's
    b"\xff\xfe\x00\x00": "UTF-32",
    b"\x00\x00\xfe\xff": "UTF-32",
    b"\xff\xfe": "UTF-16",
    b"\xfe\xff": "UTF-16",
}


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
    _check_depth(data)
    data = dict(data)
    if "schema_version" not in data:
        raise SpecError(f"schema_version is missing: a scene starts with schema_version = {SCHEMA_VERSION}")
    version = data.pop("schema_version")
    if isinstance(version, bool) or not isinstance(version, int) or version != SCHEMA_VERSION:
        raise SpecError(f"schema_version must be {SCHEMA_VERSION} (an integer), got {short(version)}")
    return _load(SceneSpec, data, "")


def _check_depth(data: Any) -> None:
    """Raise `SpecError` if lists/tables nest deeper than `MAX_DEPTH` (iterative: no recursion)."""
    stack = [(data, 1)]
    while stack:
        value, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise SpecError(f"a scene nests tables/lists at most {MAX_DEPTH} deep; this one goes deeper")
        children = value.values() if isinstance(value, dict) else value if isinstance(value, list | tuple) else ()
        stack.extend((child, depth + 1) for child in children if isinstance(child, dict | list | tuple))


def _load(cls: type, data: Any, path: str) -> Any:
    if not isinstance(data, dict):
        raise SpecError(f"{path or 'scene'} must be a table/object, got {short(data)}")
    hints = typing.get_type_hints(cls)
    known = {f.name for f in fields(cls)}
    unknown = sorted(str(k) for k in set(data) - known)
    if unknown:
        raise SpecError(f"{path or 'scene'} has unknown field(s) {short(unknown)}; valid fields are {sorted(known)}")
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
            raise SpecError(f"{path} must be a list, got {short(value)}")
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], v, f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise SpecError(f"{path} must have {len(args)} entries, got {len(value)}")
        return tuple(_coerce(a, v, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True)))
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise SpecError(f"{path} must be a number, got {short(value)}")
        try:
            return float(value)
        except OverflowError:
            raise SpecError(f"{path} must be a finite number, got {short(value)}") from None
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise SpecError(f"{path} must be an integer, got {short(value)}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise SpecError(f"{path} must be true or false, got {short(value)}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise SpecError(f"{path} must be a string, got {short(value)}")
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


def loads(text: str | bytes, fmt: str = "json") -> SceneSpec:
    """Parse JSON or TOML text (or UTF-8 bytes) into a validated `SceneSpec`; any failure is a one-line
    `SpecError` of at most ``MAX_MESSAGE`` characters."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown scene format {fmt!r}; valid formats are {list(FORMATS)}")
    try:
        return from_dict(_parse(_text(text), fmt))
    except SpecError as exc:
        raise SpecError(cap(str(exc))) from None


def _text(raw: str | bytes) -> str:
    """`raw` as text: at most `MAX_SCENE_BYTES`, UTF-8 (a UTF-8 byte-order mark is dropped)."""
    if not isinstance(raw, str | bytes):
        raise SpecError(f"scene text must be a str or bytes, got {type(raw).__name__}")
    if len(raw) > MAX_SCENE_BYTES:
        raise SpecError(f"scene is {len(raw)} bytes, over the {MAX_SCENE_BYTES}-byte limit")
    if isinstance(raw, str):
        return raw.removeprefix("\ufeff")
    for bom, name in _BOMS.items():
        if raw.startswith(bom):
            raise SpecError(f"scene is {name} text; save it as UTF-8")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise SpecError(
            f"scene is not UTF-8 text (byte {raw[exc.start]:#04x} at offset {exc.start}); save it as UTF-8"
        ) from None


def _parse(text: str, fmt: str) -> Any:
    """JSON or TOML `text` as plain data; every parser failure becomes `SpecError`."""
    if "\x00" in text:
        raise SpecError("scene text contains NUL bytes: it is binary, not JSON or TOML")
    try:
        if fmt == "json":
            return json.loads(text, object_pairs_hook=_unique_keys)
        return tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise SpecError(f"scene text is not valid {fmt.upper()}: {exc}") from None
    except RecursionError:
        raise SpecError(f"scene text nests deeper than Python can parse (the limit is {MAX_DEPTH})") from None
    except ValueError as exc:  # Python reads integers of at most 4300 digits
        if "integer string conversion" in str(exc):
            raise SpecError("scene text has an integer of over 4300 digits; no scene field takes one") from None
        raise SpecError(f"scene text is not valid {fmt.upper()}: {cap(str(exc), 120)}") from None


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """A JSON object as a dict; a key given twice is an error (JSON would silently keep the last)."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise SpecError(f"key {short(key)} appears twice in one JSON object")
        out[key] = value
    return out


def _format_of(path: Path) -> str:
    suffix = path.suffix.lower().lstrip(".")
    if suffix not in FORMATS:
        raise SpecError(cap(f"scene file {short_path(path)} must end in .json or .toml"))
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
    """Read a scene file (.json or .toml); every failure is one `SpecError` line naming the file
    (and the field), at most ``MAX_MESSAGE`` characters."""
    path = Path(path)
    fmt = _format_of(path)
    name = short_path(path)
    try:
        return from_dict(_parse(_text(_read(path)), fmt))
    except SpecError as exc:
        raise SpecError(cap(f"scene file {name}: {exc}")) from None


def _read(path: Path) -> bytes:
    """The file's bytes, refusing missing and special files and anything over `MAX_SCENE_BYTES`."""
    try:
        if not path.exists():
            raise SpecError("it does not exist")
        if not path.is_file():
            raise SpecError("it is not a regular file")
        with path.open("rb") as fh:
            raw = fh.read(MAX_SCENE_BYTES + 1)
    except OSError as exc:  # too long a name, no permission, a device error
        raise SpecError(f"it cannot be read: {exc.strerror or exc}") from None
    if len(raw) > MAX_SCENE_BYTES:
        raise SpecError(f"it is over the {MAX_SCENE_BYTES}-byte limit for a scene")
    return raw
