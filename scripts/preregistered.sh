#!/usr/bin/env bash
# The pre-registered seeds of docs/preregistration.md, two seeds at a time (one core each): each
# seed's vision + proprio pipeline, then its vision pipeline reusing that run's state teacher.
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
vp() {  # the vision + proprio pipeline of seed $1
  "$BIN/flatland-train" --profile quick --seed "$1" --out "$2/vp-s$1" > "$2/vp-s$1.log" 2>&1 || true
}
v() {  # the vision pipeline of seed $1, reusing that seed's state teacher
  printf '{"pipeline": {"teacher_from": "%s"}}\n' "$2/vp-s$1" > "$2/v-s$1.json"
  "$BIN/flatland-train" --profile quick --seed "$1" --inputs vision --config "$2/v-s$1.json" \
    --out "$2/v-s$1" > "$2/v-s$1.log" 2>&1 || true
}
export -f vp v
printf '%s\n' $seeds | xargs -P 2 -I{} bash -c 'vp {} '"$out"'; v {} '"$out"
