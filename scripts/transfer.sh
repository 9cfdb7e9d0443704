#!/usr/bin/env bash
# The fine-tuned rows of docs/transfer.md: each seed's 2D state hierarchy (RUNS_PRE/vp-sS) goes on
# training on PyBullet for BUDGET env steps, then pixel students are distilled on PyBullet's native
# camera; all seeds at once, vision + proprio first, then vision reusing that run's 3D teacher.
#   bash scripts/transfer.sh RUNS_DIR [SEED ...]      (default seeds 2 3 4)
# RUNS_PRE (default runs/pre) holds the 2D runs; BUDGET defaults to 300000; BIN as in
# scripts/preregistered.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
export BIN=${BIN:-$PWD/.venv/bin}
export PYTHONPATH=$PWD  # this checkout's code, even with another checkout's virtual environment
export RUNS_PRE=${RUNS_PRE:-runs/pre} BUDGET=${BUDGET:-300000}
export SDL_VIDEODRIVER=dummy
out=${1:?usage: scripts/transfer.sh RUNS_DIR [SEED ...]}
shift
seeds=${*:-2 3 4}
mkdir -p "$out"
vp() {  # seed $1's 2D hierarchy fine-tuned on PyBullet, then distilled into vision + proprio
  "$BIN/flatland-train" --backend pybullet --profile quick --seed "$1" --init-from "$RUNS_PRE/vp-s$1" \
    --budget "$BUDGET" --out "$2/vp-s$1" > "$2/vp-s$1.log" 2>&1 || true
}
v() {  # seed $1's vision students, distilled from the 3D teacher of run vp-s$1
  printf '{"pipeline": {"teacher_from": "%s"}}\n' "$2/vp-s$1" > "$2/v-s$1.json"
  "$BIN/flatland-train" --backend pybullet --profile quick --seed "$1" --inputs vision \
    --config "$2/v-s$1.json" --out "$2/v-s$1" > "$2/v-s$1.log" 2>&1 || true
}
export -f vp v
printf '%s\n' $seeds | xargs -P 3 -I{} bash -c 'vp {} '"$out"
printf '%s\n' $seeds | xargs -P 3 -I{} bash -c 'v {} '"$out"
