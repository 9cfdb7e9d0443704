"""Where the networks of a run live: ``auto`` (a GPU when torch sees one), ``cpu``, ``cuda`` or ``cuda:N``.

A run records the user's choice (``HRLConfig.device``, default ``auto``) and resolves it when it
builds its networks (`resolve_device`), so a run trained on a GPU with ``auto`` resumes and is
evaluated on a machine without one. Checkpoints hold CPU tensors (`to_cpu`) and are read with
``map_location="cpu"``.
"""

from __future__ import annotations

import re
from collections import OrderedDict
from typing import Any

import torch

__all__ = ["DEVICE_CHOICES", "check_device_name", "module_device", "resolve_device", "to_cpu"]

DEVICE_CHOICES = ("auto", "cpu", "cuda")
"""The values of ``--device``; a config may also name one GPU, ``cuda:N``."""

_VALID = "auto, cpu, cuda[:N]"
_PATTERN = re.compile(r"auto|cpu|cuda(:[0-9]+)?")


def check_device_name(name: Any, field: str = "device") -> str:
    """`name` if it is ``auto``, ``cpu``, ``cuda`` or ``cuda:N``; else a one-line ``ValueError`` naming
    `field` and the valid values. Says nothing about whether the machine has that device."""
    if not isinstance(name, str) or not _PATTERN.fullmatch(name):
        raise ValueError(f"{field}: {name!r} is not a device; valid: {_VALID}")
    return name


def resolve_device(name: str, field: str = "device") -> torch.device:
    """The torch device of `name`: ``auto`` -> ``cuda`` if ``torch.cuda.is_available()`` else ``cpu``.

    ``ValueError`` (one line, naming `field` and the valid values) for an unknown name, or for
    ``cuda``/``cuda:N`` when torch sees no GPU or fewer than N + 1 of them.
    """
    check_device_name(name, field)
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cpu":
        return torch.device("cpu")
    if not torch.cuda.is_available():
        raise ValueError(f"{field}: {name!r} asked for but torch sees no GPU; valid: {_VALID}")
    device = torch.device(name)
    count = torch.cuda.device_count()
    if device.index is not None and device.index >= count:
        raise ValueError(f"{field}: {name!r} asked for but torch sees {count} GPU(s) (cuda:0..cuda:{count - 1})")
    return device


def module_device(module: torch.nn.Module) -> torch.device:
    """The device of `module`'s first parameter (CPU for a module without parameters)."""
    for parameter in module.parameters():
        return parameter.device
    return torch.device("cpu")


def to_cpu(tree: Any) -> Any:
    """`tree` (tensors inside dicts, lists and tuples) with every tensor on the CPU. What holds no
    tensor off the CPU is returned as it is (the same object: saving a CPU run changes nothing);
    a dict's type and ``_metadata`` (a ``state_dict``'s) are kept."""
    if isinstance(tree, torch.Tensor):
        return tree.cpu()
    if isinstance(tree, dict):
        items = {k: to_cpu(v) for k, v in tree.items()}
        if all(items[k] is v for k, v in tree.items()):
            return tree
        out = OrderedDict(items) if isinstance(tree, OrderedDict) else dict(items)
        if hasattr(tree, "_metadata"):
            out._metadata = tree._metadata  # type: ignore[attr-defined]
        return out
    if isinstance(tree, list | tuple):
        values = [to_cpu(v) for v in tree]
        if all(a is b for a, b in zip(values, tree, strict=True)):
            return tree
        return values if isinstance(tree, list) else tuple(values)
    return tree
