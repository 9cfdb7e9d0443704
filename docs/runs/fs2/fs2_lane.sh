#!/usr/bin/env bash
# fs2_lane.sh SEED: the two-frame students of SEED from pre-registration 2's teacher, vp then v
set -u
s=$1; out=/work/main/runs/fs2; mkdir -p "$out"
cd /work/exp/fs2
export PYTHONPATH=$PWD SDL_VIDEODRIVER=dummy
BIN=/work/main/.venv/bin
printf '{"frame_stack": 2, "pipeline": {"teacher_from": "/work/main/runs/pre2/vp-s%s"}}\n' "$s" > "$out/s$s.json"
for inputs in vision+proprio vision; do
  tag=$([ "$inputs" = vision ] && echo v || echo vp)
  echo "$(date -u +%FT%T) $tag-s$s start" >> "$out/queue.log"
  "$BIN/flatland-train" --profile quick --seed "$s" --inputs "$inputs" --config "$out/s$s.json" --out "$out/$tag-s$s" > "$out/$tag-s$s.log" 2>&1; rc=$?
  echo "$(date -u +%FT%T) $tag-s$s finished rc=$rc" >> "$out/queue.log"
done
