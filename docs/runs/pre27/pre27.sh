#!/usr/bin/env bash
# Pre-registration 27: the pre-registered seeds 0-4 with the one command (vision + proprio), two at
# a time on the 2 cores, in the order 3, 1, 4, 0, 2; stopped at $STOP (first: 07:25 UTC on 2026-12-25). A later
# session goes on with `bash docs/runs/pre27/pre27.sh` again: a seed with a run directory resumes.
cd /work/main
export PYTHONPATH=/work/exp/pre27 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1 OMP_NUM_THREADS=1
D=runs/pre27
STOP=${STOP:-'2026-12-25 07:25'}
mkdir -p $D
run() {  # run SEED: start or resume vp-sSEED until it is done or the clock stops it
  local out=$D/vp-s$1 args=(--profile quick --seed "$1")
  [ -f $out/stage.json ] && args=(--resume)
  grep -q '"stage": "done"' $out/stage.json 2>/dev/null && return 0
  local left=$(( $(date -u -d "$STOP" +%s) - $(date -u +%s) ))
  [ "$left" -gt 60 ] || return 1  # (timeout 0 would mean no limit)
  echo "$(date -u +%T) start vp-s$1 ${args[*]}" >> $D/queue.log
  timeout --signal=INT "$left" \
    /work/main/.venv/bin/flatland-train "${args[@]}" --out $out >> $D/vp-s$1.log 2>&1
  rc=$?
  echo "$(date -u +%T) end vp-s$1 rc=$rc" >> $D/queue.log
  return $rc
}
lane() { for s in "$@"; do run "$s" || [ "$(date -u +%s)" -lt "$(date -u -d "$STOP" +%s)" ] || return; done; }
lane 3 4 2 & lane 1 0 & wait
