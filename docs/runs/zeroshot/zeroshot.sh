#!/usr/bin/env bash
# zero-shot rows of docs/transfer.md, code 639f105
set -uo pipefail
cd /work/exp/639f105
export PYTHONPATH=$PWD SDL_VIDEODRIVER=dummy
B=/work/main/.venv/bin P=/work/main/runs/pre O=/work/main/runs/zeroshot
mkdir -p $O
for inp in vp v; do
  $B/flatland-eval $P/$inp-s2 $P/$inp-s3 $P/$inp-s4 --backend pybullet --no-baselines --out $O/$inp-schematic > $O/$inp-schematic.log 2>&1
  $B/flatland-eval $P/$inp-s2 $P/$inp-s3 $P/$inp-s4 --backend pybullet --camera native --transfer --no-baselines --out $O/$inp-native > $O/$inp-native.log 2>&1
done
