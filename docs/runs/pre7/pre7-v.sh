#!/usr/bin/env bash
# Pre-registration 7: seed 0's vision students from the teacher of runs/pre7/vp-s0, code at 5e9d555.
cd /work/main
export PYTHONPATH=/work/exp/pre7 SDL_VIDEODRIVER=dummy
echo "v-s0 start $(date -u +%H:%M:%S)" >> runs/pre7/queue.log
/work/main/.venv/bin/flatland-train --profile quick --seed 0 --inputs vision --config runs/pre7/v-s0.json \
  --out runs/pre7/v-s0 > runs/pre7/v-s0.log 2>&1
rc=$?
echo "v-s0 end $(date -u +%H:%M:%S) rc=$rc" >> runs/pre7/queue.log
