#!/usr/bin/env bash
# The pre-registered seeds of docs/preregistration.md, two at a time (one core each): for each seed,
# the vision + proprio pipeline, then the vision pipeline reusing that run's state teacher.
#   bash scripts/preregistered.sh RUNS_DIR [SEED ...]      (default seeds 0 1 2 3 4)
# BIN (default .venv/bin of this checkout) holds flatland-train: run a frozen copy of the code
# (git worktree) with the main checkout's virtual environment, e.g.
#   BIN=/work/main/.venv/bin bash /work/exp/COMMIT/scripts/preregistered.sh /work/main/runs/pre
set -euo pipefail
cd "$(dirname "$0")/.."
export BIN=${BIN:-$PWD/.venv/bin}
export PYTHONPATH=$PWD  # this checkout's code, even with another checkout's virtual environment
out=${1:?usage: scripts/preregistered.sh RUNS_DIR [SEED ...]}
shift
seeds=${*:-0 1 2 3 4}
export SDL_VIDEODRIVER=dummy
mkdir -p "$out"
one_seed() {
  local seed=$1 out=$2
  "$BIN/flatland-train" --profile quick --seed "$seed" --out "$out/vp-s$seed" > "$out/vp-s$seed.log" 2>&1 || true
  printf '{"pipeline": {"teacher_from": "%s"}}\n' "$out/vp-s$seed" > "$out/v-s$seed.json"
  "$BIN/flatland-train" --profile quick --seed "$seed" --inputs vision --config "$out/v-s$seed.json" \
    --out "$out/v-s$seed" > "$out/v-s$seed.log" 2>&1 || true
}
export -f one_seed
printf '%s\n' $seeds | xargs -P 2 -I{} bash -c 'one_seed {} '"$out"
