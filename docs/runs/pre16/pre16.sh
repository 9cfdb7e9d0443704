#!/usr/bin/env bash
# Pre-registration 16: each snapshot (runs/pre16/vp-sS-stage1) resumed with the stop-rule branch, nice 19.
cd /work/main
export PYTHONPATH=/work/exp/fix SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1
T=/work/main/.venv/bin/flatland-train
D=runs/pre16
arm() {
  while [ ! -d $D/$1-stage1 ]; do sleep 20; done
  echo "$(date -u +%T) start $1" >> $D/queue.log
  nice -n 19 $T --resume --out $D/$1-stage1 > $D/$1.log 2>&1
  rc=$?
  echo "$(date -u +%T) end $1 rc=$rc" >> $D/queue.log
}
arm vp-s20 &
arm vp-s21 &
wait
