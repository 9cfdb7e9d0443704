#!/usr/bin/env bash
# diagnostic: polish without search decisions, seeds 4 and 0, state stages, one process per core
set -u
out=/work/main/runs/diag-nosearch; mkdir -p $out; cd /work/main
go() {
  echo "$(date -u +%FT%T) s$1 start" >> $out/queue.log
  SDL_VIDEODRIVER=dummy /work/main/.venv/bin/flatland-train --profile quick --seed $1 --inputs state \
    --config /work/main/runs/diag-nosearch/config-no-search.json --out $out/s$1 > $out/s$1.log 2>&1
  echo "$(date -u +%FT%T) s$1 finished rc=$?" >> $out/queue.log
}
go 4 &
go 0 &
wait
