#!/usr/bin/env bash
# Pre-registration 8, seed 2 from scratch: the one command, then the vision run on its teacher.
cd /work/main
export PYTHONPATH=/work/exp/pre8 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1
echo "$(date -u +%T) start vp-s2" >> runs/pre8/queue.log
/work/main/.venv/bin/flatland-train --profile quick --seed 2 --out runs/pre8/vp-s2 > runs/pre8/vp-s2.log 2>&1 &
pid=$!
# the vision run starts once the teacher (checkpoints/teacher.pt, written when distillation begins) exists
while kill -0 $pid 2>/dev/null && [ ! -f runs/pre8/vp-s2/checkpoints/teacher.pt ]; do sleep 30; done
sleep 20
echo '{"pipeline": {"teacher_from": "runs/pre8/vp-s2"}}' > runs/pre8/v-s2.json
echo "$(date -u +%T) start v-s2" >> runs/pre8/queue.log
/work/main/.venv/bin/flatland-train --profile quick --seed 2 --inputs vision --config runs/pre8/v-s2.json --out runs/pre8/v-s2 > runs/pre8/v-s2.log 2>&1
rc=$?
echo "$(date -u +%T) end v-s2 rc=$rc" >> runs/pre8/queue.log
wait $pid; rc=$?
echo "$(date -u +%T) end vp-s2 rc=$rc" >> runs/pre8/queue.log
