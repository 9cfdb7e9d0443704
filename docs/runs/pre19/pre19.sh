#!/usr/bin/env bash
# Pre-registration 19: seed 23's vision + proprio students from its pre-registration 18 teacher; stopped at 22:50 UTC.
cd /work/main
export PYTHONPATH=/work/exp/pre18 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1 OMP_NUM_THREADS=1
D=runs/pre19
mkdir -p $D
echo "$(date -u +%T) start vp-s23" >> $D/queue.log
timeout --signal=INT $(( $(date -u -d 22:50 +%s) - $(date -u +%s) )) \
  /work/main/.venv/bin/flatland-train --profile quick --seed 23 --config docs/runs/pre19/vp-s23.json \
  --out $D/vp-s23 > $D/vp-s23.log 2>&1
rc=$?
echo "$(date -u +%T) end vp-s23 rc=$rc" >> $D/queue.log
