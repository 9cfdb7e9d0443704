#!/usr/bin/env bash
# Pre-registration 24: seeds 26 and 27 with the one command, one core each; stopped at 04:12 UTC.
cd /work/main
export PYTHONPATH=/work/exp/pre24 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1 OMP_NUM_THREADS=1
D=runs/pre24
mkdir -p $D
run() {  # run SEED
  echo "$(date -u +%T) start vp-s$1" >> $D/queue.log
  timeout --signal=INT $(( $(date -u -d '2026-12-25 04:12' +%s) - $(date -u +%s) )) \
    /work/main/.venv/bin/flatland-train --profile quick --seed "$1" --out $D/vp-s$1 > $D/vp-s$1.log 2>&1
  rc=$?
  echo "$(date -u +%T) end vp-s$1 rc=$rc" >> $D/queue.log
}
run 26 & run 27 & wait
