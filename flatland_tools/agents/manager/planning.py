"""Planning over the abstract transitions a hierarchical run discovered.

Nodes are abstract states (tuples of 0/1 whose last entry is target-in-goal); a transition is
``(node, macro index) -> (next node, success rate)``, as measured by the run's own workers.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

Node = tuple[int, ...]


def best_history(tallies: Mapping[tuple[str, ...], list[int]]) -> tuple[str, ...] | None:
    """Of the histories with at least one success in `tallies` (history -> [successes, runs]),
    the one with the highest smoothed success rate ``(wins + 1) / (runs + 2)``, the shorter one on
    ties; None if none succeeded."""
    won = [(h, w, n) for h, (w, n) in tallies.items() if w > 0]
    if not won:
        return None
    return max(won, key=lambda hwn: ((hwn[1] + 1) / (hwn[2] + 2), -len(hwn[0])))[0]


def loop_cuts(plan: tuple[str, ...], nodes: Sequence[Node | None]) -> list[tuple[str, ...]]:
    """`plan` (macro-step labels) with one loop left out, for each loop of at least two macro-steps:
    where the abstract state before macro-step ``j`` (``nodes[j]``; None: not known) is the one
    before an earlier ``i``, ``plan[:i] + plan[j:]``. Distinct plans, in the order of ``(i, j)``; the
    last macro-step (the drag) is never left out."""
    cuts = []
    for i in range(len(plan)):
        for j in range(i + 2, len(plan)):
            if nodes[i] is not None and nodes[i] == nodes[j]:
                cuts.append(plan[:i] + plan[j:])
    return list(dict.fromkeys(cuts))
