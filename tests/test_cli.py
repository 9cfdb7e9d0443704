"""flatland-play, flatland-eval and flatland-train's --resume/--init-from: outputs, determinism,
clear errors (exit code 2), run directories untouched. (The pipeline's stages: tests/test_train_pipeline.py.)"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest
import torch

from flatland_tools import runs
from flatland_tools.agents.hierarchy.checkpoint import init_trainer_from, load_trainer, merge_config
from flatland_tools.agents.hierarchy.trainer import make_subtask_env, profile_config
from flatland_tools.agents.networks import MLPActorCritic
from flatland_tools.cli import eval_main, play_main, train_main
from flatland_tools.macro_steps import RELEASE


def _digest(folder: Path) -> dict[str, tuple[str, int]]:
    """(sha256, mtime in ns) of every file under `folder`: any write shows."""
    return {
        str(p.relative_to(folder)): (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns)
        for p in folder.rglob("*")
        if p.is_file()
    }


def _fails(main, argv: list[str], capsys: pytest.CaptureFixture, *expected: str) -> str:
    """Run `main(argv)`, expect exit code 2 and every `expected` text in stderr; return stderr."""
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2, err
    for text in expected:
        assert text in err, err
    return err


def test_play_writes_media_and_report(tmp_path: Path) -> None:
    play_main(["--seed", "0", "--out", str(tmp_path)])
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["success"] and [s["sub_task"] for s in report["sub_tasks"]] == [
        "grab crossbar",
        "grab stem",
        "build T",
        "drag target",
    ]
    assert (tmp_path / "episode.gif").stat().st_size > 1000
    assert (tmp_path / "film_strip.png").stat().st_size > 1000


def _smoke(out: Path, seed: int) -> Path:
    """A finished smoke pipeline run with state inputs (two decisions)."""
    config = out.parent / f"two-decisions-{seed}.json"
    config.write_text(json.dumps({"iterations": 2}))
    train_main(
        ["--profile", "smoke", "--inputs", "state", "--seed", str(seed), "--config", str(config), "--out", str(out)]
    )
    return out


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _smoke(tmp_path_factory.mktemp("runs") / "smoke", 0)


@pytest.fixture(scope="module")
def smoke_run_s1(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _smoke(tmp_path_factory.mktemp("runs") / "smoke-s1", 1)


@pytest.fixture(scope="module")
def flat_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The smallest flat baseline: one PPO rollout of 256 steps, one evaluation episode."""
    root = tmp_path_factory.mktemp("runs")
    (root / "tiny.json").write_text(json.dumps({"pipeline": {"test_episodes": 1}}))
    out = root / "flat"
    flags = ["--baseline", "flat", "--profile", "smoke", "--inputs", "state", "--budget", "256"]
    train_main([*flags, "--config", str(root / "tiny.json"), "--out", str(out)])
    return out


def _copy(run: Path, tmp_path: Path, name: str = "copy") -> Path:
    return Path(shutil.copytree(run, tmp_path / name))


def _edit_checkpoint(run: Path, edit) -> None:
    state = torch.load(run / runs.CHECKPOINT, weights_only=True)
    edit(state)
    torch.save(state, run / runs.CHECKPOINT)


def _edit_config(run: Path, **fields: object) -> None:
    config = json.loads((run / runs.CONFIG).read_text())
    (run / runs.CONFIG).write_text(json.dumps({**config, **fields}))


# -- flatland-eval ------------------------------------------------------------------------------


def test_eval_is_deterministic_and_leaves_the_runs_alone(
    smoke_run: Path, smoke_run_s1: Path, flat_run: Path, tmp_path: Path
) -> None:
    given = (smoke_run, smoke_run_s1, flat_run)
    before = [_digest(r) for r in given]
    argv = [*map(str, given), "--episodes", "2"]
    eval_main([*argv, "--out", str(tmp_path / "a")])
    eval_main([*argv, "--out", str(tmp_path / "b")])
    for name in ("table1.md", "table2.md", "tables.json", "command.txt"):
        assert (tmp_path / "a" / name).read_text() == (tmp_path / "b" / name).read_text().replace("/b", "/a")
    t1 = (tmp_path / "a" / "table1.md").read_text()
    header = t1.splitlines()[0]
    for column in ("smoke (state)", "smoke-s1 (state)", "ours, state (2 seeds)", "flat PPO: flat (state)"):
        assert f"| {column} |" in header
    assert "scripted oracle" in t1 and "100.0%" in t1  # the oracle row solves both
    flat_column = header.split(" | ").index("flat PPO: flat (state)")
    assert t1.splitlines()[2].split(" | ")[flat_column] == "—"  # no sub-tasks for the flat policy
    tables = json.loads((tmp_path / "a" / "tables.json").read_text())
    agg = tables["ours, state (2 seeds)"]
    assert agg["aggregate"] and agg["run_names"] == ["smoke (state)", "smoke-s1 (state)"]
    assert agg["overall_success"] == pytest.approx(
        (tables["smoke (state)"]["overall_success"] + tables["smoke-s1 (state)"]["overall_success"]) / 2
    )
    assert tables["flat PPO: flat (state)"]["sequence"] == [] and tables["flat PPO: flat (state)"]["episodes"] == 2
    assert (tmp_path / "a" / "command.txt").read_text().startswith("flatland-eval ")
    assert (tmp_path / "a" / "fig4_rewards.png").is_file()
    assert list((tmp_path / "a").glob("fig5_*_strip.png")) and list((tmp_path / "a").glob("episode_*.gif"))
    assert [_digest(r) for r in given] == before


def test_eval_no_per_run_and_baseline_run(smoke_run: Path, smoke_run_s1: Path, flat_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "agg"
    argv = [str(smoke_run), str(smoke_run_s1), "--baseline-run", str(flat_run), "--no-per-run", "--no-baselines"]
    eval_main([*argv, "--episodes", "1", "--out", str(out)])
    header = (out / "table1.md").read_text().splitlines()[0]
    assert header == "| sub-task | ours, state (2 seeds) | flat PPO: flat (state) |"
    assert {"smoke (state)", "smoke-s1 (state)"} <= set(json.loads((out / "tables.json").read_text()))


def test_eval_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    _fails(eval_main, [str(tmp_path / "missing")], capsys, "does not exist")
    (tmp_path / "broken" / "checkpoints").mkdir(parents=True)
    (tmp_path / "broken" / "checkpoints" / "last.pt").write_bytes(b"\x00garbage")
    before = _digest(tmp_path / "broken")
    _fails(eval_main, [str(tmp_path / "broken"), "--out", str(tmp_path / "out")], capsys, "corrupt")
    assert _digest(tmp_path / "broken") == before and not (tmp_path / "out").exists()
    _fails(eval_main, [str(tmp_path), "--backend", "mujoco"], capsys, "invalid choice")
    _fails(eval_main, ["--episodes", "2"], capsys, "at least one RUN_DIR")
    _fails(eval_main, [str(tmp_path / "broken"), "--episodes", "0"], capsys, "--episodes must be at least 1")


def test_eval_rejects_checkpoints_that_do_not_fit(
    smoke_run: Path, flat_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    out = str(tmp_path / "out")
    # config.json and the checkpoint disagree
    wrong_config = _copy(smoke_run, tmp_path, "wrong-config")
    _edit_config(wrong_config, inputs="vision")
    before = _digest(wrong_config)
    _fails(
        eval_main,
        [str(wrong_config), "--out", out],
        capsys,
        "was trained with inputs=state on scene=paper_t_tool but",
        "config.json says inputs=vision on scene=paper_t_tool",
    )
    assert _digest(wrong_config) == before
    # a worker network whose input size does not fit the environment's observation space
    misfit = _copy(smoke_run, tmp_path, "misfit")
    trainer = load_trainer(runs.load_checkpoint(smoke_run))
    macro = next(m for m in trainer.macro_steps if m.kind != RELEASE)
    env = make_subtask_env(trainer.config, macro, None)
    net = MLPActorCritic(env.observation_space["state"].shape[0] + 3, env.action_space.shape[0], hidden=128)
    env.close()
    worker = {"net": net.state_dict(), "optimizer": torch.optim.Adam(net.parameters()).state_dict()}
    worker |= {"steps": 0, "rewards": [], "success": []}
    _edit_checkpoint(misfit, lambda state: state["workers"].update({macro.label: worker}))
    before = _digest(misfit)
    _fails(
        eval_main,
        [str(misfit), "--out", out],
        capsys,
        f"checkpoint {misfit / runs.CHECKPOINT} was trained with inputs=state on scene=paper_t_tool but its worker",
        "size mismatch",
    )
    assert _digest(misfit) == before
    # a flat run whose config.json disagrees with its checkpoint
    flat = _copy(flat_run, tmp_path, "flat-wrong")
    _edit_config(flat, scene="single_stick")
    _fails(eval_main, [str(flat), "--out", out], capsys, "config.json says inputs=state on scene=single_stick")
    # a hierarchical run passed as --baseline-run; --out inside a run; native camera on pymunk
    _fails(eval_main, ["--baseline-run", str(smoke_run), "--out", out], capsys, "is not a flat-baseline run")
    _fails(eval_main, [str(smoke_run), "--out", str(smoke_run / "eval")], capsys, "never writes into a run")
    _fails(eval_main, [str(smoke_run), "--camera", "native", "--out", out], capsys, "--camera native needs")
    assert not (tmp_path / "out").exists() and not (smoke_run / "eval").exists()


# -- flatland-train --resume / --init-from --------------------------------------------------------


def test_resume_rejects_flags_that_contradict_the_checkpoint(
    smoke_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    run = _copy(smoke_run, tmp_path)
    before = _digest(run)
    resume = ["--resume", "--out", str(run)]
    _fails(train_main, [*resume, "--inputs", "vision"], capsys, "trained with inputs=state", "--inputs vision")
    _fails(train_main, [*resume, "--backend", "pybullet"], capsys, "trained with backend=pymunk", "--backend pybullet")
    _fails(
        train_main,
        [*resume, "--scene", "single_stick"],
        capsys,
        "trained with scene=paper_t_tool",
        "--scene single_stick",
    )
    assert _digest(run) == before
    train_main([*resume, "--inputs", "state", "--backend", "pymunk"])  # matching flags are fine (a finished run)
    assert json.loads((run / runs.SUMMARY).read_text())["iterations"] == 2


def test_config_given_as_json_text_says_to_pass_a_file(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "run"
    _fails(train_main, ["--config", '{"seed": 1}', "--out", str(out)], capsys, "--config", "path of a JSON file")
    assert not out.exists()


def test_resume_with_config_changes_the_run_settings_but_not_what_it_was_built_on(
    smoke_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    run = _copy(smoke_run, tmp_path)
    resume = ["--resume", "--out", str(run)]
    for fields, expected in [
        ({"seed": 99}, "changes seed"),
        ({"ddqn": {"batch_size": 8}}, "changes ddqn"),
        ({"pool_sise": 7}, "unknown config field(s) ['pool_sise']"),
        ({"pool_size": "abc"}, "'pool_size' must be an integer"),
        ({"ppo": {"learning_rate": -1}}, "'ppo.learning_rate' must be a positive"),
    ]:
        bad = tmp_path / "bad.json"
        bad.write_text(json.dumps(fields))
        before = _digest(run)
        _fails(train_main, [*resume, "--config", str(bad)], capsys, f"--config {bad}", expected)
        assert _digest(run) == before
    good = tmp_path / "polish.json"
    fields = {"search_decisions": 3, "pool_size": 7, "ppo": {"learning_rate": 1e-3}, "seed": 0}
    good.write_text(json.dumps(fields))
    train_main([*resume, "--config", str(good)])
    config = torch.load(run / runs.CHECKPOINT, weights_only=True)["config"]
    assert config["search_decisions"] == 3 and config["pool_size"] == 7 and config["ppo"]["learning_rate"] == 1e-3
    assert config["ppo"]["num_envs"] == 4  # the rest of the nested settings stay
    recorded = json.loads((run / runs.CONFIG).read_text())
    assert recorded["pool_size"] == 7 and recorded["resumed_with"] == [{"config": str(good), "fields": fields}]


def test_init_from_bad_input(smoke_run: Path, flat_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    before = _digest(smoke_run)
    out = tmp_path / "ft"
    new = ["--out", str(out)]
    _fails(train_main, ["--init-from", str(tmp_path / "missing"), *new], capsys, "does not exist")
    (tmp_path / "empty").mkdir()
    _fails(train_main, ["--init-from", str(tmp_path / "empty"), *new], capsys, "no checkpoint at")
    (tmp_path / "broken" / "checkpoints").mkdir(parents=True)
    (tmp_path / "broken" / runs.CHECKPOINT).write_bytes(b"garbage")
    _fails(train_main, ["--init-from", str(tmp_path / "broken"), *new], capsys, "corrupt")
    _fails(train_main, ["--init-from", str(flat_run), *new], capsys, "not a hierarchical")
    _fails(train_main, ["--init-from", str(smoke_run), "--resume", *new], capsys, "pass one of them")
    _fails(
        train_main,
        ["--init-from", str(smoke_run), "--scene", "single_stick", *new],
        capsys,
        "was trained with inputs=state on scene=paper_t_tool but the new run has scene=single_stick",
    )
    _fails(train_main, ["--init-from", str(smoke_run), "--out", str(smoke_run)], capsys, "already holds a run")
    assert _digest(smoke_run) == before and not out.exists()


def test_init_trainer_from_keeps_the_manager_and_workers_but_not_the_measurements(smoke_run: Path) -> None:
    state = runs.load_checkpoint(smoke_run)
    trainer = init_trainer_from(state, merge_config(state["config"], {"backend": "pybullet", "iterations": 1}))
    assert trainer.config.backend == "pybullet" and trainer.config.inputs == "state" and trainer.config.iterations == 1
    assert trainer.manager.num_steps == state["manager"]["num_steps"] > 0
    assert trainer.manager.epsilon() < 1.0
    assert trainer.novelty.state_dict()["counts"] == state["novelty"]["counts"]
    assert set(trainer.workers) == set(state["workers"])
    for label, worker in trainer.workers.items():
        for key, tensor in worker.net.state_dict().items():
            assert torch.equal(tensor, state["workers"][label]["net"][key])
        assert worker.steps == 0 and worker.rewards == []
    assert trainer.pools == {} and trainer.edges == {} and trainer.competence == {}
    assert len(trainer.reached) == len(state["reached"])  # the abstract transitions carry over
    assert trainer.iteration == 0 and trainer.env_steps == 0 and trainer.node == trainer.root
    with pytest.raises(ValueError, match="was trained with inputs=state on scene=paper_t_tool but the new run has"):
        init_trainer_from(state, merge_config(state["config"], {"inputs": "vision"}))


def test_init_from_fine_tunes_on_another_backend(smoke_run: Path, tmp_path: Path) -> None:
    before = _digest(smoke_run)
    out = tmp_path / "ft"
    one = tmp_path / "one.json"
    one.write_text(json.dumps({"iterations": 1}))
    train_main(["--backend", "pybullet", "--init-from", str(smoke_run), "--config", str(one), "--out", str(out)])
    config = json.loads((out / runs.CONFIG).read_text())
    assert config["init_from"] == str(smoke_run) and config["backend"] == "pybullet"
    assert config["inputs"] == "state" and config["seed"] == 0 and config["iterations"] == 1
    state = runs.load_checkpoint(out)
    assert state["iteration"] == 1 and state["config"]["backend"] == "pybullet" and "init_from" not in state["config"]
    assert state["manager"]["num_steps"] == runs.load_checkpoint(smoke_run)["manager"]["num_steps"] + 1
    assert _digest(smoke_run) == before
    train_main(["--resume", "--out", str(out)])  # the new run resumes (finished: nothing left to do)


SHIPPED_CONFIGS = sorted((Path(__file__).parent.parent / "configs").rglob("*.json"))


@pytest.mark.parametrize("path", SHIPPED_CONFIGS, ids=lambda p: p.name)
def test_shipped_config_files_name_only_real_fields(path: Path) -> None:
    base = profile_config("quick", inputs="state").to_dict()
    layer = json.loads(path.read_text())
    merged = merge_config(base, layer).to_dict()
    for key, value in layer.items():
        assert merged[key] == ({**base[key], **value} if isinstance(value, dict) else value), key
    assert merged != base  # each file changes something
