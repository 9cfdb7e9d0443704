#!/usr/bin/env bash
# zero-shot native rows of docs/transfer.md, one flatland-eval per run so that each finishes on its own; code 639f105
set -uo pipefail
cd /work/exp/639f105
export PYTHONPATH=$PWD SDL_VIDEODRIVER=dummy
B=/work/main/.venv/bin P=/work/main/runs/pre O=/work/main/runs/zeroshot
while pgrep -f "flatland-eval.*vp-schematic" > /dev/null; do sleep 10; done
for run in vp-s3 vp-s2 vp-s4 v-s3 v-s2 v-s4; do
  $B/flatland-eval $P/$run --backend pybullet --camera native --transfer --no-baselines --out $O/$run-native > $O/$run-native.log 2>&1
done
