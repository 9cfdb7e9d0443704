#!/usr/bin/env bash
# Pre-registration 21: seed 22's students (both inputs), then seeds 24 and 25 with the one command.
# Two lanes, one core each; every run is stopped at 01:50 UTC if not done.
cd /work/main
export PYTHONPATH=/work/exp/pre21 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1 OMP_NUM_THREADS=1
D=runs/pre21
mkdir -p $D
run() {  # run NAME SEED INPUTS [CONFIG]
  echo "$(date -u +%T) start $1" >> $D/queue.log
  local cfg=()
  [ -n "$4" ] && cfg=(--config "$4")
  timeout --signal=INT $(( $(date -u -d '2026-12-25 01:50' +%s) - $(date -u +%s) )) \
    /work/main/.venv/bin/flatland-train --profile quick --seed "$2" --inputs "$3" \
    "${cfg[@]}" --out $D/$1 > $D/$1.log 2>&1
  rc=$?
  echo "$(date -u +%T) end $1 rc=$rc" >> $D/queue.log
}
{ run vp-s22 22 vision+proprio docs/runs/pre21/vp-s22.json; run vp-s24 24 vision+proprio; } &
{ run v-s22 22 vision docs/runs/pre21/v-s22.json; run vp-s25 25 vision+proprio; } &
wait
