"""The engine-agnostic world: salient points, proprioception, connections, the magnet rule,
success tests of macro-steps (`flatland_tools.macro_steps`) — written once, on top of any backend.

Shapes: ``salient_positions()`` (n_salient, 2) metres — every magnet, then the target centre;
``proprio()`` (2 * n_joints,) float32 — joint angles (rad) then joint velocities (rad/s).

Guards: every state that comes in (`World.set_state`, `World.reset` with a layout, and checkpoint
loaders through `validate_world_state`) is checked against the scene before anything is applied
(`StateError`); after every control step a non-finite or escaped body raises `PhysicsError`
instead of returning NaN or paying a reward; a closed world raises `WorldClosedError`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flatland_tools.backends import BackendState, initial_state, make_backend, pair
from flatland_tools.backends.base import (
    Pair,
    StateError,
    check_pairs,
    check_state,
    insane_bodies,
    pose_bounds,
    where,
)
from flatland_tools.macro_steps import GOAL, PAIR, RELEASE, MacroStep, macro_steps, salient_names
from flatland_tools.spec import layout
from flatland_tools.spec.errors import short
from flatland_tools.spec.sampling import Layout, sample_layout
from flatland_tools.spec.scene import SceneSpec

_subtract, _absolute, _multiply, _max = np.subtract, np.absolute, np.multiply, np.maximum.reduce  # the guard's


class PhysicsError(RuntimeError):
    """The simulation blew up: a body's pose is NaN/inf or it left the arena (tunnelled or was thrown)."""


class WorldClosedError(RuntimeError):
    """The world (and its engine) was closed; make a new one."""


@dataclass
class WorldState:
    """A full snapshot: the backend's plain-data state plus the world's own bookkeeping."""

    backend: BackendState
    blocked: frozenset[Pair] = field(default_factory=frozenset)
    """Released pairs that may not re-weld until they separate."""
    history: tuple[str, ...] = ()
    """Labels of the macro-steps that led here from a fresh layout, oldest first (the learner's
    bookkeeping; the physics ignores it, `World.get_state` leaves it empty)."""

    def copy(self) -> WorldState:
        return WorldState(self.backend.copy(), self.blocked, self.history)


def validate_world_state(state: WorldState, spec: SceneSpec) -> None:
    """Raise `StateError` naming the first field of `state` that does not fit `spec` (shapes,
    finiteness, poses in the arena, plausible speeds, welds and blocked pairs of magnets the scene
    has, a history of labels). Checks only: nothing is changed."""
    if not isinstance(state, WorldState):
        raise StateError(f"state must be a WorldState, got {short(state)}")
    check_state(state.backend, spec)
    check_pairs("state.blocked", state.blocked, spec, one_partner=False)
    history = state.history
    if not isinstance(history, tuple) or not all(isinstance(h, str) for h in history):
        raise StateError(f"state.history must be a tuple of macro-step labels, got {short(history)}")


class World:
    """One scene on one backend, with the magnet rule applied after every control step."""

    def __init__(self, spec: SceneSpec, backend: str = "pymunk", **backend_options: Any) -> None:
        self.spec = spec
        self.backend = make_backend(backend, spec, **backend_options)
        self.backend_name = backend
        self.sites = layout.magnets(spec)
        self.site_index = layout.magnet_index(spec)
        self.body_index = layout.body_index(spec)
        self.salient = salient_names(spec)
        self.macro_steps = macro_steps(spec)
        self.compatible_pairs = layout.compatible_pairs(spec)
        self.n_joints = 3 * len(spec.arms)
        self._site_body_rows = np.array([self.body_index[m.body] for m in self.sites], dtype=int)
        self._site_offsets = np.array([m.offset for m in self.sites])
        self._target_row = self.body_index["target"]
        self._tool_sites = np.array([i for i, m in enumerate(self.sites) if m.kind == layout.TOOL], dtype=int)
        self._compatible = set(self.compatible_pairs)
        self._closed = False
        self._blocked: set[Pair] = set()
        self._status_key: tuple[Pair, ...] | None = None
        self._status: tuple[int, ...] = ()
        self._refresh()
        self._init_guard()

    # -- lifecycle ------------------------------------------------------------------------------

    def reset(self, start: Layout | np.random.Generator | None = None) -> None:
        """Arms at their initial angles; tools and target at `start` (a layout, or drawn from a Generator).

        A given layout is checked first (`StateError`, nothing applied)."""
        self._require_open()
        if isinstance(start, np.random.Generator):
            state = initial_state(self.spec, sample_layout(self.spec, start))
        else:
            state = initial_state(self.spec, start)
            if start is not None:
                check_state(state, self.spec)
        self.backend.set_state(state)
        self._blocked = set()
        self._refresh()

    def get_state(self) -> WorldState:
        """Snapshot (the backend re-seats itself, so continuing from here equals restoring this)."""
        self._require_open()
        return WorldState(self.backend.get_state(), frozenset(self._blocked))

    def set_state(self, state: WorldState) -> None:
        """Restore `state`; all or nothing: it is checked against the scene first (`StateError`)."""
        self._require_open()
        validate_world_state(state, self.spec)
        self.backend.set_state(state.backend)
        self._blocked = set(state.blocked)
        self._refresh()

    def close(self) -> None:
        """Free the engine; safe to call twice. Later calls that use the engine raise `WorldClosedError`."""
        if not self._closed:
            self._closed = True
            self.backend.close()

    @property
    def closed(self) -> bool:
        return self._closed

    def _require_open(self) -> None:
        if self._closed:
            raise WorldClosedError(f"this World ({self.backend_name}) is closed; make a new one")

    # -- control --------------------------------------------------------------------------------

    def step(self, commands: np.ndarray) -> list[Pair]:
        """Apply joint commands in [-1, 1] for one control step; returns the welds made.

        Raises `PhysicsError` if a body's pose became non-finite or left the arena."""
        if self._closed:
            self._require_open()
        self.backend.apply_action(commands)
        self.backend.step()
        self._refresh()
        gap = self._guard_gap  # |pose - centre| * scale <= 1 everywhere; NaN/inf fail (see pose_bounds)
        _subtract(self._poses, self._guard_centre, gap)  # positional out= and ufunc.reduce: ~2.5 us
        _absolute(gap, gap)
        _multiply(gap, self._guard_scale, gap)
        if not _max(gap, None) <= 1.0:
            raise self._physics_error()
        made = self._apply_magnet_rule()
        self._unblock_separated()
        return made

    def _init_guard(self) -> None:
        """Buffers of the runtime check, in the memory order of the backend's pose arrays."""
        order = "F" if self._poses.flags.f_contiguous and not self._poses.flags.c_contiguous else "C"
        centre, scale = pose_bounds(self.spec)
        self._guard_centre = np.array(centre, order=order)
        self._guard_scale = np.array(scale, order=order)
        self._guard_gap = np.empty_like(self._guard_centre)

    def _physics_error(self) -> PhysicsError:
        name = (insane_bodies(self.spec, self._poses) or [self.spec.arms[0].name + ".link0"])[0]
        pose = short(self._poses[self.body_index[name]].round(3).tolist())
        return PhysicsError(
            f"the physics blew up at t={self.time:.4g} s on {self.backend_name}: body {name} at {pose} "
            f"{where(self.spec, name)}; the solver could not hold the scene (too long a control step, too "
            f"strong motors, or a body pushed through a wall): reset the world"
        )

    def release(self, arm: str) -> list[Pair]:
        """Drop whatever the hand of `arm` holds; returns the welds removed."""
        self._require_open()
        hand = f"{arm}.hand"
        if hand not in self.site_index:
            raise ValueError(f"unknown arm {arm!r}; arms are {[a.name for a in self.spec.arms]}")
        removed = [c for c in self.backend.connections() if hand in c]
        for a, b in removed:
            self.backend.disconnect(a, b)
            self._blocked.add((a, b))
        self._connections = self.backend.connections()
        return removed

    # -- the magnet rule (written once for every backend) -----------------------------------------

    def _apply_magnet_rule(self) -> list[Pair]:
        contacts = self.backend.magnet_contacts()
        if not contacts:
            return []
        made: list[Pair] = []
        busy, joined_tools = self._occupancy(self.backend.connections())
        for key in sorted(contacts):
            if key in self._blocked or not self._weld_allowed(key, busy, joined_tools):
                continue
            self.backend.connect(*key)
            busy.update(key)
            if self._is_tool_pair(key):
                joined_tools.add(self._owners(key))
            made.append(key)
        if made:
            self._connections = self.backend.connections()
        return made

    def _occupancy(self, connections: tuple[Pair, ...]) -> tuple[set[str], set[frozenset[str]]]:
        """Magnets that hold a partner, and the pairs of tools already joined."""
        busy = {m for c in connections for m in c}
        return busy, {self._owners(c) for c in connections if self._is_tool_pair(c)}

    def _weld_allowed(self, key: Pair, busy: set[str], joined_tools: set[frozenset[str]]) -> bool:
        if key not in self._compatible:
            return False
        if key[0] in busy or key[1] in busy:
            return False  # a magnet holds one partner
        return not (self._is_tool_pair(key) and self._owners(key) in joined_tools)  # tools join at one place

    def _is_tool_pair(self, key: Pair) -> bool:
        return all(self.sites[self.site_index[m]].kind == layout.TOOL for m in key)

    def _owners(self, key: Pair) -> frozenset[str]:
        return frozenset(self.sites[self.site_index[m]].owner for m in key)

    def _unblock_separated(self) -> None:
        if not self._blocked:
            return
        limit = self.spec.magnets.release_separation * self.spec.magnets.radius
        pos = self._magnet_pos
        self._blocked = {
            (a, b)
            for a, b in self._blocked
            if np.linalg.norm(pos[self.site_index[a]] - pos[self.site_index[b]]) <= limit
        }

    # -- reads ----------------------------------------------------------------------------------

    def _refresh(self) -> None:
        self._poses = self.backend.body_poses()
        rows = self._poses[self._site_body_rows]
        magnets = np.empty((len(rows), 2))  # body position + offset * (cos, sin) of the body's angle
        np.cos(rows[:, 2], out=magnets[:, 0])
        np.sin(rows[:, 2], out=magnets[:, 1])
        magnets *= self._site_offsets[:, None]
        magnets += rows[:, :2]
        self._magnet_pos = magnets
        self._connections = self.backend.connections()

    @property
    def time(self) -> float:
        return self.backend.time

    def body_poses(self) -> np.ndarray:
        """(n_bodies, 3) poses as of the last step."""
        return self._poses

    def magnet_positions(self) -> np.ndarray:
        """(n_magnets, 2) magnet centres, metres."""
        return self._magnet_pos

    def target_pose(self) -> np.ndarray:
        """(3,) target pose."""
        return self._poses[self._target_row]

    def salient_positions(self) -> np.ndarray:
        """(n_salient, 2): magnets then the target centre."""
        row = self._target_row
        return np.concatenate((self._magnet_pos, self._poses[row : row + 1, :2]))

    def salient_position(self, name: str) -> np.ndarray:
        if name == "target":
            return self._poses[self._target_row, :2]
        return self._magnet_pos[self.site_index[name]]

    def proprio(self) -> np.ndarray:
        """Joint angles then joint velocities, shape (2 * n_joints,), float32."""
        return np.concatenate(self.backend.joint_states(), dtype=np.float32)

    def connections(self) -> tuple[Pair, ...]:
        return self._connections

    def held_by(self, arm: str) -> str | None:
        """The tool the hand of `arm` holds, or None."""
        hand = f"{arm}.hand"
        for a, b in self._connections:
            if hand in (a, b):
                other = b if a == hand else a
                return self.sites[self.site_index[other]].owner
        return None

    def connection_status(self) -> np.ndarray:
        """1.0 for each welded compatible pair (order of `compatible_pairs`), shape (n_pairs,)."""
        return np.array(self._status_bits(self._connections), dtype=np.float32)

    def _status_bits(self, connections: tuple[Pair, ...]) -> tuple[int, ...]:
        if connections != self._status_key:  # welds change rarely: recompute only then
            now = set(connections)
            self._status_key = connections
            self._status = tuple(int(p in now) for p in self.compatible_pairs)
        return self._status

    def abstract_state(self) -> tuple[int, ...]:
        """Connection status plus target-in-goal, as a hashable tuple of 0/1."""
        return (*self._status_bits(self._connections), int(self.target_in_goal()))

    def target_in_goal(self) -> bool:
        return bool(self._poses[self._target_row, 1] < self.spec.goal.y_max)

    # -- macro-steps ----------------------------------------------------------------------------

    def distance(self, step: MacroStep) -> float:
        """What the macro-step minimises, metres (0 when a release is done)."""
        if step.kind == PAIR:
            return float(np.linalg.norm(self.salient_position(step.a) - self.salient_position(step.b)))
        if step.kind == GOAL:
            return float(max(0.0, self._poses[self._target_row, 1] - self.spec.goal.y_max))
        return 0.0 if self.held_by(step.a) is None else 1.0

    def could_change_abstract_state(self, step: MacroStep) -> bool:
        """Whether success of `step` could change the abstract state from here. False for a pair that
        can only touch (two points on one body, two hands, a point and the target) and for a pair
        the magnet rule forbids now (a magnet already holds a partner, the tools are joined elsewhere);
        True for an existing weld, the goal and releases."""
        if step.kind != PAIR:
            return True
        key = pair(step.a, step.b)
        if key in self._connections:
            return True
        return self._weld_allowed(key, *self._occupancy(self._connections))

    def carried_by_arms(self, name: str) -> bool:
        """Whether salient point `name` moves with an arm: a hand, or a magnet of a tool welded to a
        hand directly or through other tools."""
        site = self.sites[self.site_index[name]] if name in self.site_index else None
        if site is None:
            return False
        if site.kind == layout.HAND:
            return True
        welds = [self._owners(c) for c in self._connections]
        carried = {arm.name for arm in self.spec.arms}
        grew = True
        while grew:  # whatever is welded to something carried is carried too
            grew = False
            for owners in welds:
                if owners & carried and not owners <= carried:
                    carried |= owners
                    grew = True
        return site.owner in carried

    def tool_to_target_distance(self) -> float:
        """Distance from the target centre to the nearest tool magnet, metres (inf without tools)."""
        if len(self._tool_sites) == 0:
            return float("inf")
        gaps = self._magnet_pos[self._tool_sites] - self._poses[self._target_row, :2]
        return float(np.sqrt((gaps**2).sum(axis=1)).min())

    def success(self, step: MacroStep) -> bool:
        """Whether the macro-step is achieved: a compatible pair is welded, an incompatible pair
        touches, the target is home, or the hand is empty."""
        if step.kind == GOAL:
            return self.target_in_goal()
        if step.kind == RELEASE:
            return self.held_by(step.a) is None
        key = pair(step.a, step.b)
        if key in self._compatible:
            return key in self._connections
        reach = 2 * self.spec.magnets.radius
        if "target" in key:
            reach = self.spec.magnets.radius + self.spec.target.size / 2
        return self.distance(step) < reach
