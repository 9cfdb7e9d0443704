#!/usr/bin/env bash
# Pre-registration 18: the state stages on seeds 22 and 23, one process per core; stopped at 22:45 UTC.
cd /work/main
export PYTHONPATH=/work/exp/pre18 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1 OMP_NUM_THREADS=1
D=runs/pre18
mkdir -p $D
run() {
  echo "$(date -u +%T) start s-s$1" >> $D/queue.log
  timeout --signal=INT $(( $(date -u -d 22:45 +%s) - $(date -u +%s) )) \
    /work/main/.venv/bin/flatland-train --profile quick --seed "$1" --inputs state --out $D/s-s$1 > $D/s-s$1.log 2>&1
  rc=$?
  echo "$(date -u +%T) end s-s$1 rc=$rc" >> $D/queue.log
}
run 22 & run 23 & wait
