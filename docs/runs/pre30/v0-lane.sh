#!/usr/bin/env bash
# a second vision lane for seed 0 (pre30.sh's run, by hand, on the core vp-s4 left free), until 16:25
# (its "end ... rc=" line shows the status of `date` in the same echo, always 0: read the run log for how it ended)
cd /work/main
export PYTHONPATH=/work/exp/pre30 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1 OMP_NUM_THREADS=1
D=runs/pre30
echo "{\"pipeline\": {\"teacher_from\": \"$D/vp-s0\"}}" > $D/v-s0.json
left=$(( $(date -u -d "2026-12-25 16:25" +%s) - $(date -u +%s) ))
echo "$(date -u +%T) start v-s0 --profile quick --seed 0 --inputs vision --config $D/v-s0.json (second lane)" >> $D/queue.log
timeout --signal=INT "$left" /work/main/.venv/bin/flatland-train --profile quick --seed 0 --inputs vision --config $D/v-s0.json --out $D/v-s0 >> $D/v-s0.log 2>&1
echo "$(date -u +%T) end v-s0 rc=$?" >> $D/queue.log
