#!/usr/bin/env bash
# pre-registration 3 launcher: waits for the two-frame trial, applies its rule, runs the two lanes
set -u
T=/work/main/runs/fs2; out=/work/main/runs/pre3; mkdir -p "$out"
until grep -q "v-s2 finished" $T/queue.log && grep -q "v-s3 finished" $T/queue.log; do sleep 20; done
mean=$(/work/main/.venv/bin/python -c "
import json
v=[json.load(open('$T/'+t+'/stage.json'))['finished']['distill']['validation'] for t in ('vp-s2','vp-s3','v-s2','v-s3')]
print(sum(v)/4)")
echo "$(date -u +%FT%T) trial mean validation $mean" >> "$out/queue.log"
/work/main/.venv/bin/python -c "import sys; sys.exit(0 if $mean >= 0.715 else 1)" || { echo "not adopted" >> "$out/queue.log"; exit 0; }
run() {  # run TAG SEED INPUTS TEACHER_DIR
  local tag=$1 s=$2 inputs=$3 teacher=$4
  if [ "$(date -u +%H%M)" -gt 1555 ]; then echo "$(date -u +%FT%T) $tag not started (after 15:55)" >> "$out/queue.log"; return; fi
  if [ -n "$teacher" ]; then printf '{"frame_stack": 2, "pipeline": {"teacher_from": "%s"}}\n' "$teacher" > "$out/$tag.json"
  else printf '{"frame_stack": 2}\n' > "$out/$tag.json"; fi
  echo "$(date -u +%FT%T) $tag start" >> "$out/queue.log"
  (cd /work/exp/fs2 && PYTHONPATH=$PWD SDL_VIDEODRIVER=dummy /work/main/.venv/bin/flatland-train --profile quick --seed "$s" \
     --inputs "$inputs" --config "$out/$tag.json" --out "$out/$tag" > "$out/$tag.log" 2>&1); rc=$?
  echo "$(date -u +%FT%T) $tag finished rc=$rc" >> "$out/queue.log"
}
( run vp-s4 4 vision+proprio ""; run v-s4 4 vision "$out/vp-s4" ) &
( run vp-s0 0 vision+proprio /work/main/runs/pre2/v-s0; run v-s0 0 vision "$out/vp-s0"
  run vp-s1 1 vision+proprio /work/main/runs/pre2/vp-s1; run v-s1 1 vision "$out/vp-s1" ) &
wait
