#!/usr/bin/env bash
# Pre-registration 9, seed 1 from scratch: the one command, then the vision run on its teacher.
cd /work/main
export PYTHONPATH=/work/exp/pre9 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1
echo "$(date -u +%T) start vp-s1" >> runs/pre9/queue.log
/work/main/.venv/bin/flatland-train --profile quick --seed 1 --out runs/pre9/vp-s1 > runs/pre9/vp-s1.log 2>&1 &
pid=$!
# the vision run starts once the teacher (checkpoints/teacher.pt, written when distillation begins) exists
while kill -0 $pid 2>/dev/null && [ ! -f runs/pre9/vp-s1/checkpoints/teacher.pt ]; do sleep 30; done
sleep 20
echo '{"pipeline": {"teacher_from": "runs/pre9/vp-s1"}}' > runs/pre9/v-s1.json
echo "$(date -u +%T) start v-s1" >> runs/pre9/queue.log
/work/main/.venv/bin/flatland-train --profile quick --seed 1 --inputs vision --config runs/pre9/v-s1.json --out runs/pre9/v-s1 > runs/pre9/v-s1.log 2>&1
rc=$?
echo "$(date -u +%T) end v-s1 rc=$rc" >> runs/pre9/queue.log
wait $pid; rc=$?
echo "$(date -u +%T) end vp-s1 rc=$rc" >> runs/pre9/queue.log
