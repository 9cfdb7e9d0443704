#!/usr/bin/env bash
# The diagnostic of seed 21's restart (docs/preregistration.md): its hierarchy with a whole budget.
cd /work/main
export PYTHONPATH=/work/exp/pre17 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1 OMP_NUM_THREADS=1
echo "$(date -u +%T) start" >> runs/diag21/queue.log
nice -n 19 /work/main/.venv/bin/flatland-train --profile quick --seed 1000021 --inputs state \
    --config docs/runs/pre17/diag21.json --out runs/diag21/s1000021 > runs/diag21/s1000021.log 2>&1
rc=$?
echo "$(date -u +%T) end rc=$rc" >> runs/diag21/queue.log
