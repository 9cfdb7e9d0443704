"""The gymnasium ids are registered on ``import flatland_tools`` (no engine imported to register)."""

from __future__ import annotations

import subprocess
import sys

from flatland_tools.registration import ENV_IDS, MAX_EPISODE_STEPS


def test_every_id_makes_an_env_in_a_fresh_interpreter_that_imported_only_gymnasium() -> None:
    code = (
        "import gymnasium as gym\n"
        f"for env_id in {list(ENV_IDS)!r}:\n"
        "    env = gym.make('flatland_tools:' + env_id)\n"
        "    obs, info = env.reset(seed=0)\n"
        "    print(env_id, env.spec.max_episode_steps)\n"
        "    env.close()\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.split("\n")[:3] == [f"{i} {MAX_EPISODE_STEPS[i]}" for i in ENV_IDS]


def test_registering_imports_no_engine() -> None:
    code = "import sys, flatland_tools; print(any(m in sys.modules for m in ('pymunk', 'pybullet', 'pygame', 'torch')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    assert out.stdout.strip() == "False"
