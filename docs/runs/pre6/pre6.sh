#!/usr/bin/env bash
# pre-registration 6: seed 4, vision + proprio and vision, one process per core
set -u
out=/work/main/runs/pre6; cd /work/exp/pre6
go() {  # go NAME [ARGS...]
  name=$1; shift
  if [ "$(date -u +%H%M)" -ge 2150 ]; then echo "$(date -u +%FT%T) $name not started (after 21:50)" >> $out/queue.log; return; fi
  echo "$(date -u +%FT%T) $name start" >> $out/queue.log
  PYTHONPATH=$PWD SDL_VIDEODRIVER=dummy /work/main/.venv/bin/flatland-train --profile quick --seed 4 "$@" \
    --out $out/$name > $out/$name.log 2>&1
  echo "$(date -u +%FT%T) $name finished rc=$?" >> $out/queue.log
}
go vp-s4 &
go v-s4 --inputs vision &
wait
