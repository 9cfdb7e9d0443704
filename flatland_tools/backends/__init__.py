"""Physics backends behind one contract, looked up lazily by name."""

from __future__ import annotations

import importlib
from typing import Any

from flatland_tools.backends.base import Backend, BackendState, StateError, check_state, initial_state, pair
from flatland_tools.spec.scene import SceneSpec

# name -> (module, class, options class, pip extra that provides the engine)
_REGISTRY: dict[str, tuple[str, str, str, str]] = {
    "pymunk": ("flatland_tools.backends.pymunk_backend", "PymunkBackend", "PymunkOptions", "pymunk"),
    "pybullet": ("flatland_tools.backends.pybullet.backend", "PybulletBackend", "PybulletOptions", "pybullet"),
}
BACKENDS = tuple(_REGISTRY)


def make_backend(name: str, spec: SceneSpec, **options: Any) -> Backend:
    """Build backend `name` (one of `BACKENDS`) for `spec`; `options` go to its options dataclass."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown backend {name!r}; valid backends are {list(BACKENDS)}")
    module_name, class_name, options_name, package = _REGISTRY[name]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name == package:
            raise ModuleNotFoundError(f"backend {name!r} needs the {package!r} package: pip install {package}") from exc
        raise
    options_cls = getattr(module, options_name)
    try:
        opts = options_cls(**options)
    except TypeError as exc:
        raise TypeError(f"bad option for backend {name!r}: {exc}") from exc
    return getattr(module, class_name)(spec, opts)


__all__ = ["BACKENDS", "Backend", "BackendState", "StateError", "check_state", "initial_state", "make_backend", "pair"]
