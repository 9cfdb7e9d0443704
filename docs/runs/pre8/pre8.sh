#!/usr/bin/env bash
# Pre-registration 8: the eight kept student runs go on to up to 4 DAgger stages (two queues, one per core).
cd /work/main
export PYTHONPATH=/work/exp/pre8 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1
queue() {
  for name in "$@"; do
    echo "$(date -u +%T) start $name" >> runs/pre8/queue.log
    /work/main/.venv/bin/flatland-train --resume --out runs/pre8/$name --config runs/pre8/stages4.json > runs/pre8/$name.resume.log 2>&1
    rc=$?
    echo "$(date -u +%T) end $name rc=$rc" >> runs/pre8/queue.log
  done
}
queue v-s4 v-s1 vp-s0 v-s3 &
queue vp-s4 vp-s1 v-s0 vp-s3 &
wait
