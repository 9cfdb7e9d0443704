#!/usr/bin/env bash
# The ablation of docs/ablation.md: the state pipeline (--inputs state) on each seed with every
# addition on ("base") and with one switched off at a time (configs/ablations/*.json), two runs at
# a time (one core each), seed by seed so that an interrupted ablation leaves whole seeds.
#   bash scripts/ablation.sh RUNS_DIR [SEED ...]      (default seeds 10 11 12)
# BUDGET (default 1500000) is every run's --budget in env steps; BIN as in scripts/preregistered.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
export BIN=${BIN:-$PWD/.venv/bin}
export PYTHONPATH=$PWD  # this checkout's code, even with another checkout's virtual environment
export BUDGET=${BUDGET:-1500000}
export SDL_VIDEODRIVER=dummy
out=${1:?usage: scripts/ablation.sh RUNS_DIR [SEED ...]}
shift
seeds=${*:-10 11 12}
mkdir -p "$out"
export OUT_DIR=$out CONFIGS=$PWD/configs/ablations
one() {  # one run: $1 = seed, $2 = base or an ablation's file name without .json
  local config=()
  [[ $2 == base ]] || config=(--config "$CONFIGS/$2.json")
  [[ -f $OUT_DIR/$2-s$1/summary.json ]] && return 0  # finished before: re-running resumes the ablation
  "$BIN/flatland-train" --profile quick --inputs state --seed "$1" --budget "$BUDGET" "${config[@]}" \
    --out "$OUT_DIR/$2-s$1" > "$OUT_DIR/$2-s$1.log" 2>&1 || true
}
export -f one
for s in $seeds; do
  for v in base no_masks greedy_plan no_tool_approach no_progress_bonus; do echo "$s $v"; done
done | xargs -P 2 -L 1 bash -c 'one "$0" "$1"'
