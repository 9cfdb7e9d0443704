"""Pre-registration 8: each student run's DAgger validations, test before/after, distill minutes."""
import json, sys
from pathlib import Path
src = {"vp-s0": "pre7/vp-s0", "v-s0": "pre7/v-s0", "vp-s1": "pre4/vp-s1", "v-s1": "pre4/v-s1",
       "vp-s3": "check/vp-s3", "v-s3": "check/v-s3", "vp-s4": "pre6/vp-s4", "v-s4": "pre6/v-s4"}
rows, before, after = [], [], []
for name, old in src.items():
    o = json.load(open(f"runs/{old}/stage.json"))["finished"]
    p = Path(f"runs/pre8/{name}/stage.json")
    n = json.load(open(p))
    f = n["finished"]
    started = "resumed_with" in json.load(open(f"runs/pre8/{name}/config.json"))
    if not started:
        rows.append(f"| {name} | {o['distill']['validation']:.0%} | not started | {o['evaluate']['test_success']:.0%} | — | |")
        continue
    if "evaluate" not in f:
        rows.append(f"| {name} | {o['distill']['validation']:.0%} | not finished ({n['stage']}, {n['phase'].get('validations')}) | {o['evaluate']['test_success']:.0%} | — | |")
        continue
    d = f["distill"]
    before.append(o["distill"]["validation"]); after.append(d["validation"])
    vals = " / ".join(f"{v:.0%}" for _, v in d["validations"])
    rows.append(f"| {name} | {o['distill']['validation']:.0%} | {vals} (kept {d['kept']}) | {o['evaluate']['test_success']:.0%} | {f['evaluate']['test_success']:.0%} | {o['distill']['wall_s']/60:.0f} -> {d['wall_s']/60:.0f} |")
print("| run | validation after stage 2 | validation per stage (kept) | test, 2 stages | test, up to 4 | distill minutes |")
print("|---|---|---|---|---|---|")
print("\n".join(rows))
if before:
    print(f"\nmean validation {sum(before)/len(before):.1%} -> {sum(after)/len(after):.1%} over {len(before)} runs")
