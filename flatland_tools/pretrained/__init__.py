"""The small trained agent shipped with the package (``flatland-play --agent pretrained``).

`AGENT` is the path of ``agent.pt``: the weights of a state-input hierarchy (the acting part of
each worker network along the run's sequence, the manager's Q-network), its config and its
sequence of macro-steps, and where it came from; no optimizer state, replay buffer or start-state
pools. `load_pretrained` rebuilds a trainer that flatland-play runs; `pretrained_state` (used by
``scripts/make_pretrained.py``) makes the file's content from a trained hierarchy. See README.md
in this folder for the agent that ships now.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from flatland_tools.agents.hierarchy.trainer import HRLTrainer

FOLDER = Path(__file__).resolve().parent
AGENT = FOLDER / "agent.pt"
"""The shipped agent's file."""


def load_pretrained(path: str | Path | None = None, device: str = "auto") -> HRLTrainer:
    """The `HRLTrainer` of a pretrained-agent file (default: the shipped `AGENT`) on `device` (``auto``,
    ``cpu``, ``cuda[:N]``); ``ValueError`` naming the file if it is missing, corrupt or does not fit
    its scene."""
    from flatland_tools.pretrained.weights import load_pretrained as load

    return load(Path(path) if path is not None else AGENT, device)


def pretrained_state(trainer: HRLTrainer, source: dict[str, Any], dtype: str = "float16") -> dict[str, Any]:
    """The content of a pretrained-agent file for `trainer` (see `weights.pretrained_state`)."""
    from flatland_tools.pretrained.weights import pretrained_state as make

    return make(trainer, source, dtype)


__all__ = ["AGENT", "FOLDER", "load_pretrained", "pretrained_state"]
