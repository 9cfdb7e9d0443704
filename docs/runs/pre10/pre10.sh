#!/usr/bin/env bash
# Resumes the run directories that setup.py made (each set back to the start of practice) with
# practice10.json, and one vision run reusing vp-s1's teacher (why these runs: docs/preregistration.md).
cd /work/main
export PYTHONPATH=/work/exp/pre10 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1
T=/work/main/.venv/bin/flatland-train
run() {  # name, then the command's arguments
  name=$1; shift
  echo "$(date -u +%T) start $name" >> runs/pre10/queue.log
  $T "$@" > runs/pre10/$name.log 2>&1
  rc=$?
  echo "$(date -u +%T) end $name rc=$rc" >> runs/pre10/queue.log
}
run vp-s1 --resume --out runs/pre10/vp-s1 --config runs/pre10/practice10.json &
run s0 --resume --out runs/pre10/s0 --config runs/pre10/practice10.json &
run s4 --resume --out runs/pre10/s4 --config runs/pre10/practice10.json &
# the vision run starts once vp-s1's teacher (checkpoints/teacher.pt, written when distillation begins) exists
while [ ! -f runs/pre10/vp-s1/checkpoints/teacher.pt ]; do sleep 20; done
sleep 20
echo '{"pipeline": {"teacher_from": "runs/pre10/vp-s1"}}' > runs/pre10/v-s1.json
run v-s1 --profile quick --seed 1 --inputs vision --config runs/pre10/v-s1.json --out runs/pre10/v-s1 &
wait
