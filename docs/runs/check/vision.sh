#!/usr/bin/env bash
cd /work/main
until [ -f runs/check/vp-s3/checkpoints/teacher.pt ]; do sleep 15; done
sleep 5
echo '{"pipeline": {"teacher_from": "runs/check/vp-s3"}}' > runs/check/v-s3.json
echo "$(date -u +%FT%T) v start" >> runs/check/queue.log
SDL_VIDEODRIVER=dummy taskset -c 1 .venv/bin/flatland-train --profile quick --seed 3 --inputs vision --config runs/check/v-s3.json --out runs/check/v-s3 > runs/check/v-s3.log 2>&1
echo "$(date -u +%FT%T) v finished rc=$?" >> runs/check/queue.log
