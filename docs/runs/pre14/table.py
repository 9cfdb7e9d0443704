"""Pre-registration 14's table: per resumed run, the DAgger validations per stage, the kept stage
before and after, success on the rule's 200 validation layouts and on the 100 test layouts before
and after, and the mean over the runs of the rule's figure.

Usage (from the repository root, with the run directories of docs/runs/pre14/pre14.sh):
``python docs/runs/pre14/table.py``
"""

import json
from pathlib import Path

BEFORE = {"v-s4": "pre8", "vp-s4": "pre8", "v-s1": "pre10", "vp-s1": "pre10"}
NAMES = ("v-s1", "vp-s4", "v-s4", "v-s2", "vp-s3", "v-s0", "v-s3", "vp-s1")


def success(tables: Path, name: str) -> float:
    """Overall success of run `name` in a flatland-eval tables.json."""
    columns = json.loads(tables.read_text())
    return next(r["overall_success"] for k, r in columns.items() if k.startswith(name + " ("))


def read(path: Path) -> dict:
    return json.loads(path.read_text())


rule = []
for name in NAMES:
    before_dir = Path("runs") / BEFORE.get(name, "pre8") / name
    after_dir = Path("runs/pre14") / name
    before, after = (read(d / "stage.json")["finished"]["distill"] for d in (before_dir, after_dir))
    mode = "vp" if name.startswith("vp") else "v"
    rule_before = success(Path(f"runs/pre14/rule-before-{mode}/tables.json"), name)
    rule_after = success(Path(f"runs/pre14/rule-after-{name}/tables.json"), name)
    tests = [read(d / "eval.json")["overall_success"] for d in (before_dir, after_dir)]
    stages = "/".join(f"{v:.0%}" for _, v in after["validations"])
    minutes = (after["wall_s"] - before["wall_s"]) / 60
    print(
        f"{name:6} stages {stages:28} kept {before['kept']} -> {after['kept']}  rule {rule_before:.1%} -> "
        f"{rule_after:.1%}  test {tests[0]:.0%} -> {tests[1]:.0%}  +{minutes:.1f} min"
    )
    rule.append((rule_before, rule_after))
mean_before, mean_after = (sum(r[i] for r in rule) / len(rule) for i in (0, 1))
gain = (mean_after - mean_before) * 100
print(f"rule mean over {len(rule)}: {mean_before:.2%} -> {mean_after:.2%} ({gain:+.2f} points)")
