#!/usr/bin/env bash
# Row 4 of docs/transfer.md: seed 3's 3D teacher validated 18% (>= 10%): vision + proprio students on the native camera.
cd /work/main
export PYTHONPATH=/work/exp/scratch3d SDL_VIDEODRIVER=dummy
echo "vp-s3 start $(date -u +%H:%M:%S)" >> runs/scratch3d/queue.log
/work/main/.venv/bin/flatland-train --backend pybullet --profile quick --seed 3 --config runs/scratch3d/vp-s3.json \
  --out runs/scratch3d/vp-s3 > runs/scratch3d/vp-s3.log 2>&1
rc=$?
echo "vp-s3 end $(date -u +%H:%M:%S) rc=$rc" >> runs/scratch3d/queue.log
