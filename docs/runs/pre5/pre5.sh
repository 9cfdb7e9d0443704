#!/usr/bin/env bash
# pre-registration 5: state stages of seeds 0-4, two lanes (one process per core)
set -u
out=/work/main/runs/pre5; cd /work/exp/pre5
go() {  # go SEED
  if [ "$(date -u +%H%M)" -ge 2030 ]; then echo "$(date -u +%FT%T) s$1 not started (after 20:30)" >> $out/queue.log; return; fi
  echo "$(date -u +%FT%T) s$1 start" >> $out/queue.log
  PYTHONPATH=$PWD SDL_VIDEODRIVER=dummy /work/main/.venv/bin/flatland-train --profile quick --seed $1 --inputs state \
    --out $out/s$1 > $out/s$1.log 2>&1
  echo "$(date -u +%FT%T) s$1 finished rc=$?" >> $out/queue.log
}
(go 0; go 3; go 1) &
(go 4; go 2) &
wait
