# Lint-clean copy of the diagnostic that ran (the same records; metrics appended per line).
"""Diagnostic (not a result): seed 1's teacher (polish's best, round 18) given practice rounds with
1M more env steps than the 5M budget left it (it had none). Reads validation layouts only."""

import json
import shutil
import sys
from pathlib import Path

from flatland_tools.agents.config import HRLConfig
from flatland_tools.agents.hierarchy import pipeline as pipe

src, out = Path("runs/pre9/vp-s1"), Path("runs/diag9/s1")
(out / "checkpoints").mkdir(parents=True, exist_ok=True)
shutil.copy(src / "checkpoints" / "teacher.pt", out / "checkpoints" / "last.pt")
data = json.loads((src / "config.json").read_text())
data["inputs"] = "state"
data["pipeline"]["budget_steps"] = 6_000_000
data.pop("resumed_with", None)
data.pop("scene_sha256", None)
config = HRLConfig.from_dict(data)


def record(metrics: dict) -> None:
    with open(out / "metrics.jsonl", "a") as f:
        f.write(json.dumps(metrics, default=str) + "\n")


run = pipe.Pipeline(out, config, record=record, log=print)
done = json.loads((src / "stage.json").read_text())["finished"]
run.stage_log.stage = "practice"
run.stage_log.finished = {k: done[k] for k in ("discover", "polish")}
trainer = run.load()
trainer.config.pipeline.budget_steps = 6_000_000
print("start", trainer.env_steps, trainer.config.pipeline.practice_rounds, flush=True)
trainer = run._practice(trainer)
print(json.dumps(pipe.StageLog.read(out).finished["practice"]), flush=True)
sys.exit(0)
