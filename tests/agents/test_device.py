"""Devices: `resolve_device` by hand, the config field and ``--device`` flag, tensors that stay on the
net's device through a PPO rollout and update, distillation's data on the device, and checkpoints
that load on the CPU whatever they were trained on. The cuda tests run only where torch sees a GPU."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces

from flatland_tools import runs
from flatland_tools.agents.buffers import LabelledBuffer, RolloutBuffer
from flatland_tools.agents.config import HRLConfig
from flatland_tools.agents.devices import check_device_name, module_device, resolve_device, to_cpu
from flatland_tools.agents.hierarchy.checkpoint import load_trainer, trainer_state_dict
from flatland_tools.agents.hierarchy.trainer import HRLTrainer, profile_config
from flatland_tools.agents.manager.ddqn import DDQNAgent, DDQNConfig
from flatland_tools.agents.networks import MLPActorCritic
from flatland_tools.agents.ppo.rollout import seeded_generator
from flatland_tools.agents.ppo.train import PPOConfig, RolloutCarry, collect_rollout, make_vec_env, ppo_update
from flatland_tools.cli import eval_main, train_main
from flatland_tools.macro_steps import MacroStep

CUDA = torch.cuda.is_available()
needs_cuda = pytest.mark.skipif(not CUDA, reason="torch sees no GPU")
no_gpu_here = pytest.mark.skipif(CUDA, reason="checks the behaviour of a machine without a GPU")


# -- resolve_device ---------------------------------------------------------------------------------


def test_resolve_device_by_hand(monkeypatch: pytest.MonkeyPatch) -> None:
    assert resolve_device("cpu") == torch.device("cpu")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == torch.device("cpu")
    for name in ("cuda", "cuda:0"):
        with pytest.raises(
            ValueError, match=r"^device: .* asked for but torch sees no GPU; valid: auto, cpu, cuda\[:N\]$"
        ):
            resolve_device(name)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    assert resolve_device("auto") == torch.device("cuda")
    assert resolve_device("cuda") == torch.device("cuda")
    assert resolve_device("cuda:1") == torch.device("cuda", 1)
    with pytest.raises(ValueError, match=r"'cuda:2' asked for but torch sees 2 GPU\(s\)"):
        resolve_device("cuda:2")


@pytest.mark.parametrize("name", ["gpu", "CUDA", "cuda:", "cuda:x", "cpu:0", "", None, 0])
def test_unknown_device_names_are_refused_naming_the_field(name: object) -> None:
    with pytest.raises(ValueError, match=r"^device: .* is not a device; valid: auto, cpu, cuda\[:N\]$"):
        resolve_device(name)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^ddqn.device: "):
        check_device_name(name, "ddqn.device")


def test_auto_is_this_machines_device() -> None:
    assert resolve_device("auto") == torch.device("cuda" if CUDA else "cpu")


def test_to_cpu_keeps_cpu_trees_as_they_are() -> None:
    net = MLPActorCritic(3, 2, hidden=8)
    state = net.state_dict()
    tree = {"net": state, "list": [torch.zeros(2), 3], "tuple": (torch.ones(1), "x"), "n": 1}
    assert to_cpu(tree) is tree  # nothing copied: saving a CPU run changes nothing
    assert to_cpu(state) is state


# -- the config field and the flag -------------------------------------------------------------------


def test_config_device_defaults_to_auto_and_is_validated() -> None:
    assert HRLConfig().device == "auto"
    assert HRLConfig.from_dict({"device": "cuda:1"}).device == "cuda:1"  # a value check, not a hardware check
    with pytest.raises(ValueError, match=r"config field 'device': 'gpu' is not a device; valid: auto, cpu, cuda"):
        HRLConfig.from_dict({"device": "gpu"})
    with pytest.raises(ValueError, match=r"config field 'device' must be a string"):
        HRLConfig.from_dict({"device": 0})


@no_gpu_here
def test_train_device_cuda_without_a_gpu_exits_2_before_the_run_directory(tmp_path: Path) -> None:
    out = tmp_path / "run"
    main = "from flatland_tools.cli import train_main; train_main()"
    cmd = [sys.executable, "-c", main, "--profile", "smoke", "--device", "cuda", "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: device: 'cuda' asked for but torch sees no GPU"), lines
    assert "Traceback" not in proc.stderr
    assert not out.exists()


@no_gpu_here
def test_config_file_asking_cuda_without_a_gpu_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    (tmp_path / "gpu.json").write_text(json.dumps({"device": "cuda"}))
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as exc:
        train_main(["--profile", "smoke", "--config", str(tmp_path / "gpu.json"), "--out", str(out)])
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert err.count("\n") == 1 and err.startswith("error: device: 'cuda' asked for"), err
    assert not out.exists()


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished smoke pipeline run with state inputs (two decisions, a few seconds), on the CPU."""
    root = tmp_path_factory.mktemp("device")
    (root / "two.json").write_text(json.dumps({"iterations": 2, "device": "cpu"}))
    out = root / "run"
    train_main(["--profile", "smoke", "--inputs", "state", "--config", str(root / "two.json"), "--out", str(out)])
    return out


@no_gpu_here
def test_a_run_recorded_on_cuda_resumes_here_with_device_cpu(
    tiny_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    run = Path(shutil.copytree(tiny_run, tmp_path / "copy"))
    for name in (runs.CONFIG,):
        data = json.loads((run / name).read_text())
        (run / name).write_text(json.dumps({**data, "device": "cuda"}))
    state = torch.load(run / runs.CHECKPOINT, weights_only=True)
    state["config"]["device"] = "cuda"
    torch.save(state, run / runs.CHECKPOINT)
    before = (run / runs.CONFIG).read_bytes()
    with pytest.raises(SystemExit) as exc:
        train_main(["--resume", "--out", str(run)])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.startswith("error: device: 'cuda' asked for") and err.count("\n") == 1, err
    assert (run / runs.CONFIG).read_bytes() == before  # nothing recorded
    with pytest.raises(SystemExit) as exc:
        train_main(["--resume", "--device", "cuda", "--out", str(run)])
    assert exc.value.code == 2
    assert (run / runs.CONFIG).read_bytes() == before
    train_main(["--resume", "--device", "cpu", "--out", str(run)])  # a finished run: only the outcome is rewritten
    assert json.loads((run / runs.CONFIG).read_text())["device"] == "cpu"
    trainer = load_trainer(runs.load_checkpoint(run))
    assert trainer.config.device == "cpu" and trainer.device == torch.device("cpu")


@no_gpu_here
def test_eval_device_cuda_without_a_gpu_exits_2_and_cpu_evaluates_a_run_recorded_on_cuda(
    tiny_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    run = Path(shutil.copytree(tiny_run, tmp_path / "copy"))
    state = torch.load(run / runs.CHECKPOINT, weights_only=True)
    state["config"]["device"] = "cuda"  # as if trained with --device cuda
    torch.save(state, run / runs.CHECKPOINT)
    argv = [str(run), "--episodes", "1", "--no-baselines", "--out", str(tmp_path / "eval")]
    with pytest.raises(SystemExit) as exc:
        eval_main([*argv, "--device", "cuda"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "device: 'cuda' asked for but torch sees no GPU" in err, err
    assert err.strip().count("\n") == 0 and err.startswith("error:"), err
    eval_main(argv)  # --device auto: the CPU here, whatever the run recorded
    assert (tmp_path / "eval" / "table1.md").is_file()


# -- training keeps its tensors on the net's device ---------------------------------------------------


class ImageEnv(gym.Env):
    """A tiny Dict env (uint8 image + float proprio) whose reward is the first action; 6 steps long."""

    def __init__(self) -> None:
        self.observation_space = spaces.Dict(
            {
                "image": spaces.Box(0, 255, (2, 36, 36, 3), np.uint8),
                "proprio": spaces.Box(-1, 1, (4,), np.float32),
            }
        )
        self.action_space = spaces.Box(-1, 1, (2,), np.float32)

    def _obs(self) -> dict[str, np.ndarray]:
        image = self.np_random.integers(0, 256, (2, 36, 36, 3), dtype=np.uint8)
        return {"image": image, "proprio": self.np_random.uniform(-1, 1, 4).astype(np.float32)}

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        self.t += 1
        return self._obs(), float(action[0]), False, self.t >= 6, {}


def _check_ppo_stays_on(device: torch.device) -> None:
    from flatland_tools.agents.networks import WorkerNet

    envs = make_vec_env(ImageEnv, 2)
    net = WorkerNet.from_spaces(envs.single_observation_space, envs.single_action_space).to(device)
    cfg = PPOConfig(num_envs=2, num_steps=8, minibatch_size=8, update_epochs=2)
    buf = RolloutBuffer(8, 2, envs.single_observation_space, (2,), device)
    generator = seeded_generator(0, device)
    collect_rollout(envs, net, buf, RolloutCarry.start(envs, 0), cfg.gamma, cfg.gae_lambda, generator)
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3)
    stats = ppo_update(net, optimizer, buf, cfg, generator)
    envs.close()
    tensors = [v for v in vars(buf).values() if isinstance(v, torch.Tensor)] + list(buf.obs.values())
    assert {t.device.type for t in tensors} == {device.type}
    assert buf.obs["image"].dtype == torch.uint8 and buf.obs["image"].shape == (8, 2, 2, 36, 36, 3)
    assert float(buf.rewards.abs().sum()) > 0  # filled
    assert module_device(net).type == device.type
    assert all(s.device.type == device.type for group in optimizer.state.values() for s in group.values() if s.dim())
    assert np.isfinite(stats["pg_loss"]) and np.isfinite(stats["v_loss"])


def test_a_ppo_rollout_and_update_keep_the_buffer_on_the_nets_device_cpu() -> None:
    _check_ppo_stays_on(torch.device("cpu"))


@needs_cuda
def test_a_ppo_rollout_and_update_keep_the_buffer_on_the_nets_device_cuda() -> None:
    _check_ppo_stays_on(torch.device("cuda"))


def test_hrl_trainer_builds_its_networks_on_the_configs_device() -> None:
    trainer = HRLTrainer(profile_config("smoke", inputs="state", device="cpu"))
    worker = trainer.worker(MacroStep("pair", "right.hand", "crossbar.0"))
    assert trainer.device == torch.device("cpu")
    assert module_device(worker.net) == torch.device("cpu") and trainer.manager.device == torch.device("cpu")


def test_distillation_data_is_appended_in_order_on_its_device() -> None:
    data = LabelledBuffer(5, "cpu")
    for start in (0, 3):  # 3 + 3 pairs into 5 slots: the 6th overwrites slot 0
        obs = {"image": torch.arange(start, start + 3, dtype=torch.uint8).reshape(3, 1)}
        data.add_batch(obs, torch.arange(start, start + 3, dtype=torch.float32).reshape(3, 1))
    assert data.size == 5 and data.pos == 1
    assert data.obs["image"][:, 0].tolist() == [5, 1, 2, 3, 4]
    assert data.actions is not None and data.actions[:, 0].tolist() == [5.0, 1.0, 2.0, 3.0, 4.0]
    big = LabelledBuffer(2, "cpu")  # more pairs than slots: the last ones, as single appends would leave them
    big.add_batch({"x": torch.arange(5.0).reshape(5, 1)}, torch.arange(5.0).reshape(5, 1))
    assert big.obs["x"][:, 0].tolist() == [4.0, 3.0] and big.pos == 1
    assert big.obs["x"].device.type == "cpu"


@needs_cuda
def test_distillation_data_lives_on_cuda() -> None:
    data = LabelledBuffer(4, "cuda")
    data.add_batch({"x": torch.ones(2, 3)}, torch.zeros(2, 6))
    batch, actions = next(data.minibatches(2, torch.Generator().manual_seed(0)))
    assert batch["x"].device.type == "cuda" and actions.device.type == "cuda"


# -- checkpoints ---------------------------------------------------------------------------------------


def _all_tensors(tree: object) -> list[torch.Tensor]:
    if isinstance(tree, torch.Tensor):
        return [tree]
    if isinstance(tree, dict):
        return [t for v in tree.values() for t in _all_tensors(v)]
    if isinstance(tree, list | tuple):
        return [t for v in tree for t in _all_tensors(v)]
    return []


def _save_and_load_on_cpu(device: str, tmp_path: Path) -> None:
    trainer = HRLTrainer(profile_config("smoke", inputs="state", device=device))
    worker = trainer.worker(MacroStep("pair", "right.hand", "crossbar.0"))
    trainer.manager.observe(np.zeros(len(trainer.root)), 0, 1.0, np.ones(len(trainer.root)), False)
    state = trainer_state_dict(trainer)
    assert {t.device.type for t in _all_tensors(state)} == {"cpu"}
    runs.save_checkpoint(tmp_path, state)
    loaded = load_trainer(runs.load_checkpoint(tmp_path), device="cpu")  # map_location cpu, built on the CPU
    again = next(iter(loaded.workers.values()))
    assert loaded.device == torch.device("cpu") and module_device(again.net).type == "cpu"
    for name, tensor in worker.net.state_dict().items():
        assert torch.equal(again.net.state_dict()[name], tensor.cpu())
    for name, tensor in trainer.manager.q.state_dict().items():
        assert torch.equal(loaded.manager.q.state_dict()[name], tensor.cpu())


def test_a_checkpoint_loads_on_the_cpu(tmp_path: Path) -> None:
    _save_and_load_on_cpu("cpu", tmp_path)


@needs_cuda
def test_a_checkpoint_trained_on_cuda_loads_on_the_cpu(tmp_path: Path) -> None:
    _save_and_load_on_cpu("cuda", tmp_path)


@no_gpu_here
def test_a_checkpoint_that_names_cuda_loads_here_when_asked_for_cpu(tmp_path: Path) -> None:
    state = trainer_state_dict(HRLTrainer(profile_config("smoke", inputs="state", device="cpu")))
    state["config"]["device"] = "cuda"
    with pytest.raises(ValueError, match="device: 'cuda' asked for but torch sees no GPU"):
        load_trainer(state)
    assert load_trainer(state, device="auto").device == torch.device("cpu")


def test_ddqn_state_dict_is_on_the_cpu_and_agent_resolves_auto() -> None:
    agent = DDQNAgent(3, 2, DDQNConfig(device="auto"))
    assert agent.device == resolve_device("auto")
    assert {t.device.type for t in _all_tensors(agent.state_dict())} == {"cpu"}


def test_the_shipped_pretrained_agent_loads_on_the_cpu() -> None:
    from flatland_tools.pretrained import load_pretrained

    trainer = load_pretrained(device="cpu")
    assert trainer.device == torch.device("cpu")
    assert all(module_device(w.net).type == "cpu" for w in trainer.workers.values())
