"""Planning over the abstract transitions a hierarchical run discovered.

Nodes are abstract states (tuples of 0/1 whose last entry is target-in-goal); a transition is
``(node, macro index) -> (next node, success rate)``, as measured by the run's own workers.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Mapping

Node = tuple[int, ...]


def most_reliable_path(
    transitions: Mapping[tuple[Node, int], tuple[Node, float]], start: Node, step_cost: float = 1e-3
) -> list[int] | None:
    """Macro indices of the most reliable path from `start` to a goal node (last entry 1), or None.

    Dijkstra with cost ``-log(success rate) + step_cost`` per transition: the path that maximises
    the product of success rates, the shorter one on ties.
    """
    graph: dict[Node, list[tuple[int, Node, float]]] = {}
    for (node, action), (nxt, rate) in transitions.items():
        graph.setdefault(node, []).append((action, nxt, rate))
    best = {start: 0.0}
    heap: list[tuple[float, int, Node, list[int]]] = [(0.0, 0, start, [])]
    pushed = 0
    while heap:
        cost, _, node, path = heapq.heappop(heap)
        if node[-1]:
            return path
        if cost > best.get(node, math.inf):
            continue
        for action, nxt, rate in graph.get(node, []):
            new = cost - math.log(max(rate, 1e-6)) + step_cost
            if new < best.get(nxt, math.inf):
                best[nxt] = new
                pushed += 1
                heapq.heappush(heap, (new, pushed, nxt, [*path, action]))
    return None


def best_history(tallies: Mapping[tuple[str, ...], list[int]]) -> tuple[str, ...] | None:
    """Of the histories with at least one success in `tallies` (history -> [successes, runs]),
    the one with the highest smoothed success rate ``(wins + 1) / (runs + 2)``, the shorter one on
    ties; None if none succeeded."""
    won = [(h, w, n) for h, (w, n) in tallies.items() if w > 0]
    if not won:
        return None
    return max(won, key=lambda hwn: ((hwn[1] + 1) / (hwn[2] + 2), -len(hwn[0])))[0]
