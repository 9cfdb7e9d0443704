#!/usr/bin/env bash
# Pixel-student runs that reuse existing teachers (pipeline.teacher_from), in two queues, one per core.
cd /work/main
export PYTHONPATH=/work/exp/pre11 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1
T=/work/main/.venv/bin/flatland-train
mkdir -p runs/pre11
run() {  # name, seed, inputs, teacher run
  name=$1
  echo "{\"pipeline\": {\"teacher_from\": \"$4\"}}" > runs/pre11/$name.json
  echo "$(date -u +%T) start $name" >> runs/pre11/queue.log
  $T --profile quick --seed "$2" --inputs "$3" --config runs/pre11/$name.json --out runs/pre11/$name > runs/pre11/$name.log 2>&1
  rc=$?
  echo "$(date -u +%T) end $name rc=$rc" >> runs/pre11/queue.log
}
(run vp-s1 1 vision+proprio runs/pre10/vp-s1; run vp-s3 3 vision+proprio runs/pre8/vp-s3; run v-s1 1 vision runs/pre10/vp-s1) &
(run vp-s4 4 vision+proprio runs/pre10/s4; run vp-s0 0 vision+proprio runs/pre10/s0; run vp-s2 2 vision+proprio runs/pre8/vp-s2) &
wait
