#!/usr/bin/env bash
# Pre-registration 22: the vision students of seeds 24 and 25, one core each; stopped at 01:45 UTC.
cd /work/main
export PYTHONPATH=/work/exp/pre21 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1 OMP_NUM_THREADS=1
D=runs/pre22
mkdir -p $D
run() {  # run NAME SEED
  echo "$(date -u +%T) start $1" >> $D/queue.log
  timeout --signal=INT $(( $(date -u -d '2026-12-25 01:45' +%s) - $(date -u +%s) )) \
    /work/main/.venv/bin/flatland-train --profile quick --seed "$2" --inputs vision \
    --config docs/runs/pre22/$1.json --out $D/$1 > $D/$1.log 2>&1
  rc=$?
  echo "$(date -u +%T) end $1 rc=$rc" >> $D/queue.log
}
run v-s24 24 & run v-s25 25 & wait
