"""Scene spec: validation names the field, serialisation round-trips exactly, presets are sane."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from flatland_tools.spec import (
    PRESETS,
    ArmSpec,
    SceneSpec,
    SpecError,
    ToolSpec,
    dumps,
    layout,
    load,
    loads,
    paper_t_tool,
    resolve_scene,
    sample_layout,
    save,
    single_stick,
)
from flatland_tools.spec.kinematics import hand_position, link_poses

SCENES_DIR = Path(__file__).resolve().parents[2] / "scenes"


@pytest.mark.parametrize("name", sorted(PRESETS))
@pytest.mark.parametrize("fmt", ["json", "toml"])
def test_round_trip_is_exact(name: str, fmt: str) -> None:
    spec = PRESETS[name]()
    assert loads(dumps(spec, fmt), fmt) == spec


@pytest.mark.parametrize("suffix", [".json", ".toml"])
def test_save_load_file_atomic(tmp_path: Path, suffix: str) -> None:
    spec = paper_t_tool()
    path = save(spec, tmp_path / f"scene{suffix}")
    assert load(path) == spec
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary file left behind


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_scene_files_in_repo_match_presets(name: str) -> None:
    for suffix in (".json", ".toml"):
        assert load(SCENES_DIR / f"{name}{suffix}") == PRESETS[name](), f"regenerate scenes/{name}{suffix}"


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (lambda s: dataclasses.replace(s, tools=(dataclasses.replace(s.tools[0], length=-1.0),)), "tools[0].length"),
        (lambda s: dataclasses.replace(s, arms=(dataclasses.replace(s.arms[0], max_speed=math.nan),)), "max_speed"),
        (
            lambda s: dataclasses.replace(s, arms=(dataclasses.replace(s.arms[0], initial_angles=(0.0, 0.0, 0.0)),)),
            "arms[0].initial_angles[0]",
        ),
        (lambda s: dataclasses.replace(s, arms=(s.arms[0], s.arms[0])), "used twice"),
        (lambda s: dataclasses.replace(s, tools=(ToolSpec(position=(5.0, 0.5)),)), "tools[0].position"),
        (lambda s: dataclasses.replace(s, tools=(ToolSpec(magnets=(0.6,)),)), "tools[0].magnets[0]"),
    ],
)
def test_validation_names_the_field(change, field: str) -> None:
    with pytest.raises(SpecError, match=field.replace("[", r"\[").replace("]", r"\]")):
        change(paper_t_tool())


def test_bad_files_give_clear_errors(tmp_path: Path) -> None:
    data = json.loads(dumps(paper_t_tool()))
    data["tools"][1]["lenght"] = 0.4
    (tmp_path / "typo.json").write_text(json.dumps(data))
    with pytest.raises(SpecError, match=r"tools\[1\] has unknown field\(s\) \['lenght'\]"):
        load(tmp_path / "typo.json")
    data = json.loads(dumps(paper_t_tool()))
    data["arena"]["width"] = "wide"
    (tmp_path / "type.json").write_text(json.dumps(data))
    with pytest.raises(SpecError, match=r"arena\.width must be a number"):
        load(tmp_path / "type.json")
    data["schema_version"] = 99
    (tmp_path / "version.json").write_text(json.dumps(data))
    with pytest.raises(SpecError, match="schema_version must be 1"):
        load(tmp_path / "version.json")
    (tmp_path / "broken.toml").write_text("[arena\nwidth = ")
    with pytest.raises(SpecError, match="not valid TOML"):
        load(tmp_path / "broken.toml")
    with pytest.raises(SpecError, match="does not exist"):
        load(tmp_path / "missing.json")
    with pytest.raises(SpecError, match=r"\.json or \.toml"):
        load(tmp_path / "scene.yaml")


def test_resolve_scene_names_presets() -> None:
    assert resolve_scene("single_stick") == single_stick()
    assert resolve_scene(None) == paper_t_tool()
    with pytest.raises(SpecError, match="paper_t_tool"):
        resolve_scene("no_such_scene")


def test_paper_scene_names_and_macro_counts() -> None:
    spec = paper_t_tool()
    assert [m.name for m in layout.magnets(spec)] == [
        "left.hand",
        "right.hand",
        "stem.0",
        "stem.1",
        "crossbar.0",
        "crossbar.1",
        "crossbar.2",
    ]
    # hands x 5 tool magnets + stem x crossbar magnets
    assert len(layout.compatible_pairs(spec)) == 2 * 5 + 2 * 3


def test_paper_invariants_reach() -> None:
    """Target out of reach of either bare hand for every layout; tools within reach."""
    spec = paper_t_tool()
    rng = np.random.default_rng(0)
    for _ in range(200):
        poses = sample_layout(spec, rng).poses
        target = np.array(poses["target"][:2])
        for arm in spec.arms:
            nearest_face = np.linalg.norm(target - np.array(arm.base)) - spec.target.size / 2
            assert nearest_face > arm.reach + spec.magnets.radius
        for tool in spec.tools:
            x, y, a = poses[tool.name]
            nearest = min(
                np.linalg.norm(np.array([x, y]) + f * tool.length * np.array([np.cos(a), np.sin(a)]) - arm.base)
                for f in tool.magnets
                for arm in spec.arms
            )
            assert nearest < spec.arms[0].reach - 0.05


def test_forward_kinematics_by_hand() -> None:
    arm = ArmSpec(base=(1.0, 0.0), link_lengths=(0.3, 0.2, 0.1), initial_angles=(math.pi / 2, 0.0, 0.0))
    q = np.array([math.pi / 2, -math.pi / 2, 0.0])
    np.testing.assert_allclose(hand_position(arm, q), [1.3, 0.3], atol=1e-12)
    poses = link_poses(arm, q)
    np.testing.assert_allclose(poses[0], [1.0, 0.15, math.pi / 2], atol=1e-12)
    np.testing.assert_allclose(poses[1], [1.1, 0.3, 0.0], atol=1e-12)
    np.testing.assert_allclose(poses[2], [1.25, 0.3, 0.0], atol=1e-12)


def test_sampling_is_seeded() -> None:
    spec = paper_t_tool()
    a = sample_layout(spec, np.random.default_rng(3)).poses
    b = sample_layout(spec, np.random.default_rng(3)).poses
    c = sample_layout(spec, np.random.default_rng(4)).poses
    assert a == b and a != c


def test_a_general_scene_builds() -> None:
    spec = SceneSpec(name="three_tools", arms=(ArmSpec(),), tools=(ToolSpec(name="a"), ToolSpec(name="b")))
    assert len(layout.bodies(spec)) == 3 + 2 + 1


# -- physical validation (flatland_tools/spec/physical.py) ---------------------------------------------


def _physics(spec: SceneSpec, **changes) -> SceneSpec:
    return dataclasses.replace(spec, physics=dataclasses.replace(spec.physics, **changes))


def _arms(spec: SceneSpec, **changes) -> SceneSpec:
    return dataclasses.replace(spec, arms=tuple(dataclasses.replace(a, **changes) for a in spec.arms))


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_presets_sit_inside_the_stable_ranges(name: str) -> None:
    spec = PRESETS[name]()
    _physics(spec, control_dt=0.1)  # the paper's step is the longest stable one
    _physics(spec, control_dt=0.05)
    fast = tuple(dataclasses.replace(a, max_speed=3.0) for a in spec.arms)
    dataclasses.replace(spec, arms=fast, physics=dataclasses.replace(spec.physics, control_dt=0.05))  # fine, ...
    with pytest.raises(SpecError, match=r"arms\[0\]\.max_speed x physics\.control_dt must be at most 0\.15 rad"):
        _arms(spec, max_speed=3.0)  # ... not at 0.1 s
    with pytest.raises(SpecError, match=r"physics\.control_dt must be in \[0\.001, 0\.1\]"):
        _physics(spec, control_dt=0.1001)
    with pytest.raises(SpecError, match=r"arms\[0\]\.max_torque must be at most"):
        _arms(spec, max_torque=150.0)


def test_bare_reach_is_checked_only_where_the_scene_asks() -> None:
    spec = paper_t_tool()
    near = dataclasses.replace(spec.target, position=(0.90, 0.60), needs_tool=False)
    assert dataclasses.replace(spec, target=near).target.position == (0.90, 0.60)
    with pytest.raises(SpecError, match=r"out of reach of every bare hand \(target\.needs_tool is true\)"):
        dataclasses.replace(spec, target=dataclasses.replace(near, needs_tool=True))


def test_a_tool_turned_by_its_jitter_must_stay_inside() -> None:
    spec = paper_t_tool()
    stem = spec.tool("stem")
    with pytest.raises(SpecError, match=r"tools\[0\] must start inside the arena .* reaches y=-"):
        dataclasses.replace(spec, tools=(dataclasses.replace(stem, position=(0.4, 0.1), angle=1.2), spec.tools[1]))


def test_loader_errors_are_one_short_line_naming_the_file(tmp_path: Path) -> None:
    path = tmp_path / "big.json"
    path.write_text(" " * 2_000_000)
    with pytest.raises(SpecError, match=r"^scene file '.*big\.json': it is over the 1000000-byte limit"):
        load(path)
    path = tmp_path / "utf16.toml"
    path.write_bytes(dumps(paper_t_tool(), "toml").encode("utf-16"))
    with pytest.raises(SpecError, match=r"utf16\.toml': scene is UTF-16 text; save it as UTF-8$"):
        load(path)
    with pytest.raises(SpecError, match="integer of over 4300 digits"):
        loads('{"schema_version": ' + "1" * 5000 + "}")
    with pytest.raises(SpecError, match=r"schema_version must be 1 \(an integer\), got True"):
        loads('{"schema_version": true}')
