"""Copies of run directories of runs/pre8 set back to the start of practice (stage.json: discover
and polish finished; checkpoint: polish's best state, the teacher), some of them as state runs."""

import json
import shutil
import sys
from pathlib import Path

for src_name, dest_name, inputs in (("vp-s1", "vp-s1", None), ("vp-s0", "s0", "state"), ("vp-s4", "s4", "state")):
    src, dest = Path("runs/pre8") / src_name, Path("runs/pre10") / dest_name
    (dest / "checkpoints").mkdir(parents=True)
    for f in ("config.json", "scene.json", "metrics.csv"):
        shutil.copy(src / f, dest / f)
    shutil.copy(src / "checkpoints" / "teacher.pt", dest / "checkpoints" / "last.pt")
    if (src / "checkpoints" / "attempt-1.pt").is_file():
        shutil.copy(src / "checkpoints" / "attempt-1.pt", dest / "checkpoints" / "attempt-1.pt")
    if inputs:
        config = json.loads((dest / "config.json").read_text())
        config["inputs"] = inputs
        (dest / "config.json").write_text(json.dumps(config, indent=2))
    log = json.loads((src / "stage.json").read_text())
    log["finished"] = {k: log["finished"][k] for k in ("discover", "polish")}
    log["stage"], log["phase"] = "practice", {}
    log["wall_s"] = {k: log["wall_s"][k] for k in ("discover", "polish")}
    (dest / "stage.json").write_text(json.dumps(log, indent=2))
    print(dest, log["finished"]["polish"]["validation"], file=sys.stderr)
