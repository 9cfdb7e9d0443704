#!/usr/bin/env bash
# v-s3 started at once (before 05:00, the rule's last start) instead of after vp-s0 in the first queue
cd /work/main
export PYTHONPATH=/work/exp/pre8 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1
echo "$(date -u +%T) start v-s3 (the first queue stopped after starting vp-s0; vp-s0 goes on)" >> runs/pre8/queue.log
/work/main/.venv/bin/flatland-train --resume --out runs/pre8/v-s3 --config runs/pre8/stages4.json > runs/pre8/v-s3.resume.log 2>&1
rc=$?
echo "$(date -u +%T) end v-s3 rc=$rc" >> runs/pre8/queue.log
