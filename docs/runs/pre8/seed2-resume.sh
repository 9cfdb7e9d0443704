#!/usr/bin/env bash
# seed 2's students go on (--resume) on the idle cores after the session's report; for the next session
cd /work/main
export PYTHONPATH=/work/exp/pre8 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1
for n in vp-s2 v-s2; do
  ( echo "$(date -u +%T) resume $n" >> runs/pre8/queue.log
    /work/main/.venv/bin/flatland-train --resume --out runs/pre8/$n >> runs/pre8/$n.log 2>&1
    rc=$?; echo "$(date -u +%T) end $n rc=$rc" >> runs/pre8/queue.log ) &
done
wait
