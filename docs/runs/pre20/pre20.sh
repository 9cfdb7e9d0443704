#!/usr/bin/env bash
# Pre-registration 20: seed 22's vision + proprio and seed 23's vision students; stopped at 22:58 UTC.
cd /work/main
export PYTHONPATH=/work/exp/pre18 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1 OMP_NUM_THREADS=1
D=runs/pre20
mkdir -p $D
run() {  # run NAME SEED INPUTS
  echo "$(date -u +%T) start $1" >> $D/queue.log
  timeout --signal=INT $(( $(date -u -d 22:58 +%s) - $(date -u +%s) )) \
    /work/main/.venv/bin/flatland-train --profile quick --seed "$2" --inputs "$3" \
    --config docs/runs/pre20/$1.json --out $D/$1 > $D/$1.log 2>&1
  rc=$?
  echo "$(date -u +%T) end $1 rc=$rc" >> $D/queue.log
}
run vp-s22 22 vision+proprio & run v-s23 23 vision & wait
