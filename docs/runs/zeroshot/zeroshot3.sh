#!/usr/bin/env bash
# zero-shot native rows for the vision runs of docs/transfer.md, one flatland-eval per run; code 639f105
set -uo pipefail
cd /work/exp/639f105
export PYTHONPATH=$PWD SDL_VIDEODRIVER=dummy
B=/work/main/.venv/bin P=/work/main/runs/pre O=/work/main/runs/zeroshot
for run in "$@"; do
  $B/flatland-eval $P/$run --backend pybullet --camera native --transfer --no-baselines --out $O/$run-native > $O/$run-native.log 2>&1
done
