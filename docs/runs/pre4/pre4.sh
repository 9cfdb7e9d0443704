#!/usr/bin/env bash
# pre-registration 4: seed 1 vision + proprio, then seed 1 vision from its teacher once that exists
set -u
out=/work/main/runs/pre4; cd /work/exp/fs2
go() {  # go TAG INPUTS CONFIG_JSON
  if [ "$(date -u +%H%M)" -ge 1750 ]; then echo "$(date -u +%FT%T) $1 not started (after 17:50)" >> $out/queue.log; return; fi
  echo "$3" > $out/$1.json; echo "$(date -u +%FT%T) $1 start" >> $out/queue.log
  PYTHONPATH=$PWD SDL_VIDEODRIVER=dummy /work/main/.venv/bin/flatland-train --profile quick --seed 1 --inputs $2 \
    --config $out/$1.json --out $out/$1 > $out/$1.log 2>&1
  echo "$(date -u +%FT%T) $1 finished rc=$?" >> $out/queue.log
}
go vp-s1 vision+proprio '{"frame_stack": 2, "pipeline": {"discover_steps": 5000000}}' &
until [ -f $out/vp-s1/stage.json ] && /work/main/.venv/bin/python -c "
import json,sys; f=json.load(open('$out/vp-s1/stage.json'))['finished']; sys.exit(0 if 'practice' in f else 1)" 2>/dev/null; do
  sleep 30; grep -q "vp-s1 finished" $out/queue.log 2>/dev/null && break; done
go v-s1 vision '{"frame_stack": 2, "pipeline": {"discover_steps": 5000000, "teacher_from": "'$out'/vp-s1"}}'
wait
