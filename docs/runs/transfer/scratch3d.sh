#!/usr/bin/env bash
# Row 4 of docs/transfer.md: 3D from scratch, seeds 2 and 3 at once, then 4.
cd /work/main
export PYTHONPATH=/work/exp/scratch3d SDL_VIDEODRIVER=dummy
BIN=/work/main/.venv/bin
one() {
  echo "seed $1 start $(date -u +%H:%M:%S)" >> runs/scratch3d/queue.log
  "$BIN/flatland-train" --backend pybullet --profile quick --seed "$1" --inputs state --budget 300000 \
    --out runs/scratch3d/s$1 > runs/scratch3d/s$1.log 2>&1
  rc=$?
  echo "seed $1 end $(date -u +%H:%M:%S) rc=$rc" >> runs/scratch3d/queue.log
}
one 2 & one 3 & wait -n; one 4; wait
