"""A hostile-input corpus: every case must end in the documented error type with one short line
that names the field or the file, and must change nothing.

Groups (counted in `test_corpus_sizes`): scene fields (``scene_cases.json``), scene files
(``files/`` plus a few generated here: 50 MB, deep nesting, long values), actions, states, reset
options (``options_cases.json``) and the episode lifecycle (finished, closed).
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from gymnasium.error import ClosedEnvironmentError, ResetNeeded

from flatland_tools.backends import StateError
from flatland_tools.envs import ManagerEnv, SubtaskEnv, ToolEnv
from flatland_tools.spec import SpecError, dumps, load, paper_t_tool
from flatland_tools.spec.errors import MAX_MESSAGE
from flatland_tools.world import World, WorldState

HERE = Path(__file__).parent
SCENE_CASES = json.loads((HERE / "scene_cases.json").read_text())["cases"]
OPTION_CASES = json.loads((HERE / "options_cases.json").read_text())["cases"]
RAW_FILES = sorted((HERE / "files").iterdir())


def assert_one_line(exc: BaseException, *must_contain: str) -> None:
    """The message is one line of at most MAX_MESSAGE characters holding every `must_contain`."""
    text = str(exc)
    assert "\n" not in text and len(text) <= MAX_MESSAGE, text
    for part in must_contain:
        assert part in text, f"{part!r} not in {text!r}"


# -- scene fields ------------------------------------------------------------------------------------


def set_path(data: dict[str, Any], path: str, value: Any) -> None:
    """Set ``a.b[1].c`` in nested dicts/lists."""
    keys = [int(k) if k.isdigit() else k for k in re.findall(r"[^.\[\]]+", path)]
    for key in keys[:-1]:
        data = data[key]
    data[keys[-1]] = value


@pytest.mark.parametrize("case", SCENE_CASES, ids=[c["id"] for c in SCENE_CASES])
def test_scene_field(case: dict[str, Any], tmp_path: Path) -> None:
    data = json.loads(dumps(paper_t_tool()))
    set_path(data, case["path"], case["value"])
    path = tmp_path / f"{case['id']}.json"
    path.write_text(json.dumps(data))
    with pytest.raises(SpecError) as info:
        load(path)
    assert_one_line(info.value, path.name, case["expect"])


# -- scene files -------------------------------------------------------------------------------------


def _good() -> str:
    return dumps(paper_t_tool())


GENERATED = {  # the corpus files too big to keep in the repository: name -> content
    "fifty_megabytes.json": lambda: b"[" + b"0," * 25_000_000 + b"0]",
    "fifty_megabytes_spaces.toml": lambda: b" " * 50_000_000,
    "deep_json_recursion.json": lambda: b"[" * 100_000 + b"]" * 100_000,
    "long_bad_value.json": lambda: _good().replace(
        '"name": "paper_t_tool"', '"name": ' + json.dumps(["x" * 999] * 200)
    ),
    "long_unknown_keys.json": lambda: _good().replace(
        '"schema_version": 1,', '"schema_version": 1, ' + ", ".join(f'"k{"y" * 500}{i}": 0' for i in range(50)) + ","
    ),
    "a_directory.json": None,
    "missing.toml": None,
    "scene.yaml": None,
    "name_too_long.json": None,
}


def generated_file(tmp: Path, name: str) -> Path:
    if name == "a_directory.json":
        (tmp / name).mkdir()
    if name == "name_too_long.json":
        return tmp / ("d" * 1000) / name
    make = GENERATED[name]
    if make is not None:
        content = make()
        (tmp / name).write_bytes(content if isinstance(content, bytes) else content.encode())
    return tmp / name


@pytest.mark.parametrize("name", [p.name for p in RAW_FILES])
def test_scene_file_bytes(name: str) -> None:
    path = HERE / "files" / name
    with pytest.raises(SpecError) as info:
        load(path)
    assert_one_line(info.value, name)


@pytest.mark.parametrize("name", sorted(GENERATED))
def test_scene_file_generated(name: str, tmp_path: Path) -> None:
    path = generated_file(tmp_path, name)
    with pytest.raises(SpecError) as info:
        load(path)
    assert_one_line(info.value, name)


def test_a_utf8_bom_and_the_scene_files_still_load(tmp_path: Path) -> None:
    path = tmp_path / "bom.json"
    path.write_bytes(b"\xef\xbb\xbf" + dumps(paper_t_tool()).encode())
    assert load(path) == paper_t_tool()


# -- actions -----------------------------------------------------------------------------------------

BOX_ACTIONS = {
    "python_bool": (True, TypeError),
    "bool_array": (np.ones(6, dtype=bool), TypeError),
    "bool_list": ([True] * 6, TypeError),
    "nan": (np.full(6, np.nan), ValueError),
    "inf": (np.array([np.inf, 0, 0, 0, 0, 0]), ValueError),
    "short": (np.zeros(5), ValueError),
    "column": (np.zeros((6, 1)), ValueError),
    "scalar": (0.5, ValueError),
    "string": ("forward", TypeError),
    "string_list": (["a"] * 6, TypeError),
    "none": (None, TypeError),
    "objects": (np.array([object()] * 6), TypeError),
    "complex": (np.zeros(6, dtype=complex), TypeError),
    "dict": ({"left": 1.0}, TypeError),
}
MANAGER_ACTIONS = {
    "true": (True, TypeError),
    "false": (False, TypeError),
    "numpy_true": (np.True_, TypeError),
    "float": (1.5, ValueError),
    "negative": (-1, ValueError),
    "one_past_end": (31, ValueError),
    "huge": (10**30, ValueError),
    "string": ("1", ValueError),
    "none": (None, ValueError),
    "array": (np.array([1]), ValueError),
    "nan": (float("nan"), ValueError),
}


@pytest.fixture(scope="module")
def box_envs():
    envs = {"ToolEnv": ToolEnv(inputs="state"), "SubtaskEnv": SubtaskEnv(inputs="state")}
    yield envs
    for env in envs.values():
        env.close()


@pytest.fixture(scope="module")
def manager_env():
    env = ManagerEnv(inputs="state")
    yield env
    env.close()


@pytest.mark.parametrize("env_name", ["ToolEnv", "SubtaskEnv"])
@pytest.mark.parametrize("case", sorted(BOX_ACTIONS))
def test_box_action(case: str, env_name: str, box_envs) -> None:
    env = box_envs[env_name]
    env.reset(seed=0)
    before = env.world.get_state()
    action, error = BOX_ACTIONS[case]
    with pytest.raises(error) as info:
        env.step(action)
    assert_one_line(info.value, "joint commands")
    assert env.world.get_state().backend.equals(before.backend)


@pytest.mark.parametrize("case", sorted(MANAGER_ACTIONS))
def test_manager_action(case: str, manager_env) -> None:
    manager_env.reset(seed=0)
    before = manager_env.world.get_state()
    action, error = MANAGER_ACTIONS[case]
    with pytest.raises(error) as info:
        manager_env.step(action)
    assert_one_line(info.value, "manager action")
    assert manager_env.world.get_state().backend.equals(before.backend)


# -- states ------------------------------------------------------------------------------------------


def _with(state: WorldState, **changes: Any) -> WorldState:
    return WorldState(dataclasses.replace(state.backend, **changes), state.blocked, state.history)


def _arr(state: WorldState, key: str, index: tuple, value: float) -> np.ndarray:
    out = getattr(state.backend, key).copy()
    out[index] = value
    return out


STATE_CASES = {
    "pose_nan": (lambda s: _with(s, poses=_arr(s, "poses", (7, 0), np.nan)), "state.poses"),
    "pose_inf_angle": (lambda s: _with(s, poses=_arr(s, "poses", (6, 2), np.inf)), "state.poses"),
    "pose_1e6": (lambda s: _with(s, poses=_arr(s, "poses", (6, 0), 1e6)), "state.poses[6] (stem)"),
    "pose_past_the_wall": (lambda s: _with(s, poses=_arr(s, "poses", (8, 1), -0.2)), "state.poses[8] (target)"),
    "link_off_its_arm": (lambda s: _with(s, poses=_arr(s, "poses", (2, 1), 1.05)), "state.poses[2] (left.link2)"),
    "pose_wrong_shape": (lambda s: _with(s, poses=s.backend.poses[:-1]), "state.poses"),
    "pose_two_columns": (lambda s: _with(s, poses=s.backend.poses[:, :2]), "state.poses"),
    "pose_list": (lambda s: _with(s, poses=s.backend.poses.tolist()), "state.poses"),
    "pose_bool": (lambda s: _with(s, poses=s.backend.poses > 0), "state.poses"),
    "pose_complex": (lambda s: _with(s, poses=s.backend.poses.astype(complex)), "state.poses"),
    "pose_objects": (lambda s: _with(s, poses=s.backend.poses.astype(object)), "state.poses"),
    "velocity_nan": (lambda s: _with(s, velocities=_arr(s, "velocities", (6, 1), np.nan)), "state.velocities"),
    "velocity_1e6": (lambda s: _with(s, velocities=_arr(s, "velocities", (6, 0), 1e6)), "state.velocities"),
    "spin_1e6": (lambda s: _with(s, velocities=_arr(s, "velocities", (6, 2), 1e6)), "state.velocities[:, 2]"),
    "joint_angle_nan": (lambda s: _with(s, joint_angles=_arr(s, "joint_angles", (1,), np.nan)), "state.joint_angles"),
    "joint_angle_100": (lambda s: _with(s, joint_angles=_arr(s, "joint_angles", (4,), 100.0)), "state.joint_angles[4]"),
    "joint_rate_1e9": (
        lambda s: _with(s, joint_velocities=_arr(s, "joint_velocities", (0,), 1e9)),
        "state.joint_velocities",
    ),
    "joint_angles_short": (lambda s: _with(s, joint_angles=s.backend.joint_angles[:3]), "state.joint_angles"),
    "command_5": (lambda s: _with(s, commands=_arr(s, "commands", (0,), 5.0)), "state.commands"),
    "command_nan": (lambda s: _with(s, commands=_arr(s, "commands", (0,), np.nan)), "state.commands"),
    "time_nan": (lambda s: _with(s, time=float("nan")), "state.time"),
    "time_negative": (lambda s: _with(s, time=-1.0), "state.time"),
    "time_string": (lambda s: _with(s, time="0"), "state.time"),
    "weld_unknown_magnet": (
        lambda s: _with(s, connections=(("left.hand", "moon.0"),), weld_poses={("left.hand", "moon.0"): (0, 0, 0)}),
        "state.connections",
    ),
    "weld_unsorted": (
        lambda s: _with(s, connections=(("stem.0", "left.hand"),), weld_poses={("stem.0", "left.hand"): (0, 0, 0)}),
        "state.connections",
    ),
    "weld_same_tool": (
        lambda s: _with(s, connections=(("stem.0", "stem.1"),), weld_poses={("stem.0", "stem.1"): (0, 0, 0)}),
        "state.connections",
    ),
    "weld_magnet_twice": (
        lambda s: _with(
            s,
            connections=(("left.hand", "stem.0"), ("left.hand", "stem.1")),
            weld_poses={("left.hand", "stem.0"): (0.2, 0, 0), ("left.hand", "stem.1"): (0.2, 0, 0)},
        ),
        "state.connections",
    ),
    "welds_a_string": (lambda s: _with(s, connections="left.hand-stem.0"), "state.connections"),
    "weld_pose_missing": (lambda s: _with(s, connections=(("left.hand", "stem.0"),)), "state.weld_poses"),
    "weld_pose_nan": (
        lambda s: _with(
            s, connections=(("left.hand", "stem.0"),), weld_poses={("left.hand", "stem.0"): (np.nan, 0, 0)}
        ),
        "state.weld_poses",
    ),
    "weld_pose_far": (
        lambda s: _with(s, connections=(("left.hand", "stem.0"),), weld_poses={("left.hand", "stem.0"): (5.0, 0, 0)}),
        "state.weld_poses",
    ),
    "blocked_unknown": (lambda s: WorldState(s.backend, frozenset({("left.hand", "moon.0")})), "state.blocked"),
    "blocked_int": (lambda s: WorldState(s.backend, 5), "state.blocked"),
    "history_string": (lambda s: WorldState(s.backend, s.blocked, "abc"), "state.history"),
    "not_a_world_state": (lambda s: {"poses": []}, "WorldState"),
    "backend_not_a_state": (lambda s: WorldState({"poses": []}), "BackendState"),
}


@pytest.fixture(scope="module", params=["pymunk", "pybullet"])
def world(request: pytest.FixtureRequest):
    w = World(paper_t_tool(), request.param)
    w.reset(np.random.default_rng(0))
    yield w
    w.close()


@pytest.mark.parametrize("case", sorted(STATE_CASES))
def test_state(case: str, world: World) -> None:
    make, field = STATE_CASES[case]
    before = world.get_state()
    bad = make(before)
    with pytest.raises(StateError) as info:
        world.set_state(bad)
    assert_one_line(info.value, field)
    after = world.get_state()  # all or nothing: the world is where it was
    assert after.backend.equals(before.backend) and after.blocked == before.blocked


# -- reset options -----------------------------------------------------------------------------------


def make_env(name: str):
    if name == "ToolEnv":
        return ToolEnv(inputs="state")
    if name == "ManagerEnv":
        return ManagerEnv(inputs="state")
    env = SubtaskEnv(inputs="state")
    if name == "SubtaskPool":
        states = []
        for seed in (0, 1):
            env.reset(seed=seed)
            states.append(env.world.get_state())
        env.set_start_states(states)
    return env


@pytest.mark.parametrize("case", OPTION_CASES, ids=[c["id"] for c in OPTION_CASES])
def test_reset_options(case: dict[str, Any]) -> None:
    env = make_env(case["env"])
    error = {"TypeError": TypeError, "ValueError": ValueError}[case["error"]]
    with pytest.raises(error, match=case["match"]) as info:
        env.reset(seed=0, options=case["options"])
    assert_one_line(info.value)
    env.close()


# -- episode lifecycle -------------------------------------------------------------------------------


def finished_subtask(kind: str) -> SubtaskEnv:
    """A SubtaskEnv whose episode just ended by `kind` (a release succeeds at once; a cap of 1 truncates)."""
    if kind == "terminated":
        env = SubtaskEnv(macro_step="release left", inputs="state", max_steps=5)
    else:
        env = SubtaskEnv(inputs="state", max_steps=1)
    env.reset(seed=0)
    _, _, terminated, truncated, _ = env.step(np.zeros(6))
    assert (terminated, truncated) == (kind == "terminated", kind == "truncated")
    return env


@pytest.mark.parametrize("kind", ["terminated", "truncated"])
def test_stepping_a_finished_episode_asks_for_reset(kind: str) -> None:
    env = finished_subtask(kind)
    before = env.world.get_state()
    with pytest.raises(ResetNeeded) as info:
        env.step(np.zeros(6))
    assert_one_line(info.value, f"{kind}=True", "reset()")
    assert env.world.get_state().backend.equals(before.backend)
    env.reset(seed=0)
    env.step(np.zeros(6))  # a reset starts a new episode
    env.close()


def test_tool_and_manager_env_truncation_asks_for_reset() -> None:
    tool = ToolEnv(inputs="state", max_steps=1)
    tool.reset(seed=0)
    assert tool.step(np.zeros(6))[3]
    with pytest.raises(ResetNeeded):
        tool.step(np.zeros(6))
    manager = ManagerEnv(inputs="state", max_macro_steps=1)
    manager.reset(seed=0)
    release = [m.label for m in manager.macro_steps].index("release left")
    assert manager.step(release)[3]
    with pytest.raises(ResetNeeded, match="ManagerEnv: this episode has ended"):
        manager.step(release)
    tool.close()
    manager.close()


@pytest.mark.parametrize("backend", ["pymunk", "pybullet"])
@pytest.mark.parametrize("call", ["step", "reset", "render"])
def test_calls_after_close(call: str, backend: str) -> None:
    env = ToolEnv(backend=backend, inputs="state", render_mode="rgb_array")
    env.reset(seed=0)
    env.close()
    env.close()  # twice is fine (gymnasium's check_env needs it)
    calls = {"step": lambda: env.step(np.zeros(6)), "reset": lambda: env.reset(seed=0), "render": env.render}
    with pytest.raises(ClosedEnvironmentError) as info:
        calls[call]()
    assert_one_line(info.value, "ToolEnv is closed")


def test_corpus_sizes() -> None:
    """The count of cases per group (reported in the closing note of issue 21)."""
    sizes = {
        "scene fields": len(SCENE_CASES),
        "scene files": len(RAW_FILES) + len(GENERATED),
        "actions": 2 * len(BOX_ACTIONS) + len(MANAGER_ACTIONS),
        "states (x2 backends)": len(STATE_CASES),
        "reset options": len(OPTION_CASES),
        "episode lifecycle": 2 + 2 + 6,
    }
    print(sizes)
    assert all(n > 0 for n in sizes.values())
