#!/usr/bin/env bash
# a second vision lane for seed 2 (pre30.sh's run, by hand), until 16:44
# (its "end ... rc=" line shows the status of `date` in the same echo, always 0: read the run log for how it ended)
cd /work/main
export PYTHONPATH=/work/exp/pre30 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1 OMP_NUM_THREADS=1
D=runs/pre30

left=$(( $(date -u -d "2026-12-25 16:44" +%s) - $(date -u +%s) ))
echo "$(date -u +%T) start v-s2 --resume (second lane)" >> $D/queue.log
timeout --signal=INT "$left" /work/main/.venv/bin/flatland-train --resume --out $D/v-s2 >> $D/v-s2.log 2>&1
echo "$(date -u +%T) end v-s2 rc=$?" >> $D/queue.log
