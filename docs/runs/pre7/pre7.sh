#!/usr/bin/env bash
# Pre-registration 7: seed 0, the one command (vision + proprio), code at 5e9d555.
cd /work/main
export PYTHONPATH=/work/exp/pre7 SDL_VIDEODRIVER=dummy
BIN=/work/main/.venv/bin
echo "vp-s0 start $(date -u +%H:%M:%S)" >> runs/pre7/queue.log
"$BIN/flatland-train" --profile quick --seed 0 --out runs/pre7/vp-s0 > runs/pre7/vp-s0.log 2>&1
rc=$?
echo "vp-s0 end $(date -u +%H:%M:%S) rc=$rc" >> runs/pre7/queue.log
