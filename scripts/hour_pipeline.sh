#!/usr/bin/env bash
# The whole pixel pipeline on 2 cores, timed stage by stage:
#   1. race: one state-input hierarchy per seed in SEEDS, in parallel (one core each), each with
#      --stop-at-goal; the first to bring the target home wins and the others are stopped;
#   2. polish: the winner follows its plan POLISH times, training the workers that fail on it;
#   3. distil: its workers into the paper's pixel network (DAgger, ROUNDS rounds, 2 processes);
#   4. evaluate: 100 episodes on the evaluation layouts (seeds 1000-1099, strict protocol).
# Usage: bash scripts/hour_pipeline.sh [SEEDS="2 3"] [ROUNDS=8] [POLISH=10] [INPUTS=vision+proprio] [OUT=runs/hour]
set -euo pipefail
cd "$(dirname "$0")/.."
for arg in "$@"; do export "${arg?}"; done
SEEDS=${SEEDS:-"2 3"} ROUNDS=${ROUNDS:-8} POLISH=${POLISH:-10} INPUTS=${INPUTS:-vision+proprio} OUT=${OUT:-runs/hour}
export SDL_VIDEODRIVER=dummy
bin=.venv/bin
mkdir -p "$OUT"
log="$OUT/pipeline.log"
start=$(date +%s)
stage() { echo "[$(($(date +%s) - start)) s] $*" | tee -a "$log"; }

stage "race: seeds $SEEDS"
declare -A pids
for seed in $SEEDS; do
    "$bin/flatland-train" --profile quick --inputs state --seed "$seed" --iterations 1500 \
        --config configs/quick_state_shared_drag.json --stop-at-goal --no-eval \
        --out "$OUT/state-s$seed" >"$OUT/state-s$seed.log" 2>&1 &
    pids[$seed]=$!
done
winner=""
while [ -z "$winner" ]; do
    sleep 10
    for seed in $SEEDS; do
        if grep -q "first goal at decision" "$OUT/state-s$seed.log" 2>/dev/null; then winner=$seed; break; fi
    done
    alive=0
    for seed in $SEEDS; do kill -0 "${pids[$seed]}" 2>/dev/null && alive=1; done
    if [ -z "$winner" ] && [ "$alive" = 0 ]; then stage "no seed found the goal"; exit 1; fi
done
for seed in $SEEDS; do
    [ "$seed" = "$winner" ] || kill -TERM "${pids[$seed]}" 2>/dev/null || true
done
wait || true
teacher="$OUT/state-s$winner"
stage "race won by seed $winner ($(grep -o 'first goal at decision [0-9]*' "$teacher.log"))"

decisions=$(python3 -c "import json, sys; print(json.load(open(sys.argv[1]))['iterations'])" "$teacher/summary.json")
"$bin/flatland-train" --out "$teacher" --resume --iterations "$decisions" --polish "$POLISH" --no-eval \
    >>"$teacher.log" 2>&1
stage "polished ($POLISH rounds)"

student="$OUT/distilled-${INPUTS/+/_}-s$winner"
"$bin/flatland-train" --distill-from "$teacher" --inputs "$INPUTS" --distill-rounds "$ROUNDS" \
    --distill-processes 2 --no-eval --out "$student" >"$student.log" 2>&1
stage "distilled ($ROUNDS rounds, $INPUTS)"

"$bin/flatland-eval" "$student" "$teacher" --backend pymunk --episodes 100 --seed 1000 --no-baselines \
    --out "$OUT/eval" >"$OUT/eval.log" 2>&1
stage "evaluated: $(grep -i 'overall' "$OUT/eval/table1.md" | head -1)"
stage "total $(( ($(date +%s) - start) / 60 )) min"
