"""``flatland-train`` runs the whole pipeline unattended: every stage in order, a record of each, a
pixel agent distilled from its state teacher, the test layouts read only by the last stage, and
``--resume`` after Ctrl-C or kill -9 ending where an uninterrupted run ends."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from flatland_tools import runs
from flatland_tools.agents.hierarchy import pipeline as pipe
from flatland_tools.agents.hierarchy.trainer import HRLTrainer
from flatland_tools.cli import eval_main, train_main
from flatland_tools.cli.train_args import train_parser
from flatland_tools.spec.layout_ranges import TEST


def _config(tmp_path: Path, **fields: object) -> Path:
    path = tmp_path / "config.json"
    path.write_text(json.dumps(fields))
    return path


def _smoke(out: Path, *flags: str) -> list[str]:
    return ["--profile", "smoke", "--seed", "3", "--out", str(out), *flags]


def test_help_shows_the_flags_a_user_needs() -> None:
    flags = {o for a in train_parser()._actions for o in a.option_strings if o.startswith("--")} - {"--help"}
    user = {"--scene", "--backend", "--inputs", "--profile", "--seed", "--out", "--resume", "--config", "--budget"}
    assert flags == user | {"--init-from", "--baseline", "--device"}


def test_a_pixel_run_goes_through_every_stage_and_reports_on_test_layouts(tmp_path: Path) -> None:
    out = tmp_path / "run"
    train_main(_smoke(out, "--inputs", "vision"))
    stages = pipe.StageLog.read(out)
    assert stages.stage == "done"
    assert set(stages.finished) == {"discover", "polish", "practice", "distill", "evaluate"}
    assert all(stages.finished[s]["wall_s"] >= 0 for s in stages.finished)
    teacher = runs.load_checkpoint(out, pipe.TEACHER)
    agent = runs.load_checkpoint(out)
    assert teacher["config"]["inputs"] == "state" and agent["config"]["inputs"] == "vision"
    assert json.loads((out / runs.CONFIG).read_text())["inputs"] == "vision"
    result = json.loads((out / "eval.json").read_text())
    assert result["layouts"] == "test" and result["first_seed"] == TEST.seed(0)
    assert [e["seed"] for e in result["per_episode"]] == [TEST.seed(i) for i in range(3)]
    assert "overall_success" in result["manager_greedy"]
    summary = json.loads((out / runs.SUMMARY).read_text())
    assert summary["test_success"] == result["overall_success"]
    assert set(summary["wall_s_per_stage"]) >= {"discover", "distill", "evaluate"}
    assert json.loads((out / runs.SEQUENCE).read_text())["manager_greedy"]


def test_only_the_evaluation_stage_resets_an_env_on_a_test_layout(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from flatland_tools.envs import ManagerEnv, SubtaskEnv, ToolEnv

    seen: list[tuple[bool, int]] = []
    evaluating = {"now": False}
    for env_class in (ManagerEnv, SubtaskEnv, ToolEnv):
        real = env_class.reset

        def watched(self: object, *, seed: int | None = None, options: object = None, _real: object = real) -> object:
            if seed is not None:
                seen.append((evaluating["now"], seed))
            return _real(self, seed=seed, options=options)

        monkeypatch.setattr(env_class, "reset", watched)
    real_evaluate = pipe.Pipeline._evaluate

    def evaluate(self: pipe.Pipeline, trainer: HRLTrainer) -> HRLTrainer:
        evaluating["now"] = True
        return real_evaluate(self, trainer)

    monkeypatch.setattr(pipe.Pipeline, "_evaluate", evaluate)
    train_main(_smoke(tmp_path / "run", "--inputs", "vision"))
    training = [seed for during_eval, seed in seen if not during_eval]
    assert training and all(seed not in TEST for seed in training)
    assert any(seed in TEST for during_eval, seed in seen if during_eval)


def _final_weights(out: Path) -> dict[str, torch.Tensor]:
    state = runs.load_checkpoint(out)
    return {f"{k}/{name}": t for k, w in state["workers"].items() for name, t in w["net"].items()}


def _same_run(a: Path, b: Path) -> None:
    wa, wb = _final_weights(a), _final_weights(b)
    assert wa.keys() == wb.keys()
    for key in wa:
        assert torch.equal(wa[key], wb[key]), key
    ea, eb = (json.loads((d / "eval.json").read_text()) for d in (a, b))
    assert ea["per_episode"] == eb["per_episode"]
    assert [r["macro_step"] for r in runs.read_metrics(a)] == [r["macro_step"] for r in runs.read_metrics(b)]


def test_ctrl_c_then_resume_ends_where_an_uninterrupted_run_ends(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    config = _config(tmp_path, iterations=4, pipeline={"budget_steps": 10**9})
    train_main(_smoke(tmp_path / "whole", "--inputs", "state", "--config", str(config)))
    real_step, calls = HRLTrainer.step, {"n": 0}

    def interrupted_step(self: HRLTrainer, *args: object, **kwargs: object) -> dict:
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real_step(self, *args, **kwargs)

    monkeypatch.setattr(HRLTrainer, "step", interrupted_step)
    out = tmp_path / "cut"
    with pytest.raises(SystemExit) as exc:
        train_main(_smoke(out, "--inputs", "state", "--config", str(config)))
    assert exc.value.code == 130 and "resume with --resume" in capsys.readouterr().err
    assert pipe.StageLog.read(out).stage == "discover" and not (out / "eval.json").exists()
    monkeypatch.setattr(HRLTrainer, "step", real_step)
    train_main(["--resume", "--out", str(out)])
    _same_run(tmp_path / "whole", out)


def test_kill_9_then_resume_ends_where_an_uninterrupted_run_ends(tmp_path: Path) -> None:
    config = _config(tmp_path, iterations=6, pipeline={"budget_steps": 10**9})
    train_main(_smoke(tmp_path / "whole", "--inputs", "state", "--config", str(config)))
    out = tmp_path / "killed"
    command = [sys.executable, "-c", "from flatland_tools.cli import train_main; train_main()"]
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy"}
    proc = subprocess.Popen([*command, *_smoke(out, "--inputs", "state", "--config", str(config))], env=env)
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if (out / runs.METRICS).is_file() and len(runs.read_metrics(out)) >= 3:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    for path in out.rglob("*.json"):
        json.loads(path.read_text())  # nothing half-written
    train_main(["--resume", "--out", str(out)])
    _same_run(tmp_path / "whole", out)
    eval_main(
        [str(out), "--episodes", "1", "--no-baselines", "--out", str(tmp_path / "eval")]
    )  # a resumed run evaluates
    assert json.loads((tmp_path / "eval" / "tables.json").read_text())


def test_a_run_can_reuse_another_runs_teacher(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    first = tmp_path / "vp"
    train_main(_smoke(first, "--inputs", "vision+proprio"))
    second = tmp_path / "v"
    reuse = _config(tmp_path, pipeline={"teacher_from": str(first)})
    train_main(_smoke(second, "--inputs", "vision", "--config", str(reuse)))
    stages = pipe.StageLog.read(second)
    for stage in ("discover", "polish", "practice"):
        assert stages.finished[stage]["reused_from"] == str(first)
        assert stages.wall_s[stage] == pipe.StageLog.read(first).wall_s[stage]  # the teacher's time counts
    ours, theirs = (runs.load_checkpoint(d, pipe.TEACHER)["workers"] for d in (second, first))
    assert ours.keys() == theirs.keys()
    for key in ours:
        for name, tensor in ours[key]["net"].items():
            assert torch.equal(tensor, theirs[key]["net"][name])
    assert runs.load_checkpoint(second)["config"]["inputs"] == "vision"
    third = tmp_path / "v2"  # a pixel-only setting may differ from the teacher's run: the students get it
    two_frames = _config(tmp_path, pipeline={"teacher_from": str(first)}, frame_stack=2)
    train_main(_smoke(third, "--inputs", "vision", "--config", str(two_frames)))
    students = runs.load_checkpoint(third)
    assert students["config"]["frame_stack"] == 2
    first_convs = [w["net"]["cnn.0.weight"] for w in students["workers"].values()]
    assert first_convs and all(conv.shape[1] == 2 * 3 for conv in first_convs)  # 2 RGB frames
    other_seed = _config(tmp_path, pipeline={"teacher_from": str(first)}, seed=4)
    with pytest.raises(SystemExit):
        train_main(["--profile", "smoke", "--config", str(other_seed), "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert "other settings:" in err and "seed" in err and not (tmp_path / "x").exists()


def test_tensorboard_has_cleanrl_scalars_per_worker_and_the_managers(tmp_path: Path) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out = tmp_path / "run"
    train_main(_smoke(out, "--inputs", "state"))
    events = EventAccumulator(str(out / "tensorboard"))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    for tag in ("td_loss", "epsilon", "q_chosen", "q_max", "novel_states", "reward", "env_steps"):
        assert f"manager/{tag}" in tags
    workers = {t.split("/")[0] for t in tags if "/losses/" in t}
    assert workers
    for worker in workers:
        for tag in ("policy_loss", "value_loss", "entropy", "approx_kl", "clipfrac", "explained_variance"):
            assert f"{worker}/losses/{tag}" in tags
        assert f"{worker}/charts/SPS" in tags


def test_the_paper_method_trains_pixel_workers_in_the_hierarchy_and_follows_the_ddqn(tmp_path: Path) -> None:
    tiny = _config(
        tmp_path,
        iterations=1,
        worker_steps=128,
        worker_max_steps=30,
        ppo={"num_envs": 2, "num_steps": 64, "minibatch_size": 64, "update_epochs": 1},
        pipeline={"test_episodes": 1, "validation_episodes": 1},
    )
    out = tmp_path / "paper"
    train_main(["--profile", "paper_method", "--inputs", "vision", "--config", str(tiny), "--out", str(out)])
    stages = pipe.StageLog.read(out)
    assert "distill" not in stages.finished and stages.stage == "done"
    agent = runs.load_checkpoint(out)
    assert agent["config"]["inputs"] == "vision" and agent["config"]["plan"] == "greedy"
    assert not agent["config"]["mask_macro_steps"] and agent["config"]["goal_approach_scale"] == 0.0
    assert not (out / pipe.TEACHER).exists()
    result = json.loads((out / "eval.json").read_text())
    assert result["manager_greedy"]["sequence"] == result["sequence"]  # the plan is the DDQN's greedy sequence


def test_a_run_stopped_before_its_first_checkpoint_resumes_from_the_start(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def interrupted(self: HRLTrainer, *args: object, **kwargs: object) -> dict:
        raise KeyboardInterrupt

    real_step = HRLTrainer.step
    monkeypatch.setattr(HRLTrainer, "step", interrupted)
    out = tmp_path / "run"
    with pytest.raises(SystemExit):
        train_main(_smoke(out, "--inputs", "state"))
    assert not (out / runs.CHECKPOINT).exists() and pipe.StageLog.read(out).stage == "discover"
    monkeypatch.setattr(HRLTrainer, "step", real_step)
    train_main(["--resume", "--out", str(out)])
    assert pipe.StageLog.read(out).stage == "done"
