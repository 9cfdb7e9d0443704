#!/usr/bin/env bash
# Pre-registration 27, second part: the vision students of seeds 0-4 from the vision + proprio runs'
# state teachers (`pipeline.teacher_from`), two at a time, in the order 3, 1, 4, 0, 2, each once its
# teacher's run is past practice; stopped at $STOP. Run again to go on (a started run resumes).
cd /work/main
export PYTHONPATH=/work/exp/pre27 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1 OMP_NUM_THREADS=1
D=runs/pre27
STOP=${STOP:?set STOP, e.g. STOP="2026-12-26 07:12"}
teacher_ready() {  # the vp run of seed $1 is past practice (its teacher.pt is final)
  python3 -c "import json, sys; sys.exit(json.load(open('$D/vp-s$1/stage.json'))['stage'] not in ('distill', 'evaluate', 'done'))" 2>/dev/null
}
run() {  # run SEED: start or resume v-sSEED until it is done or the clock stops it
  local out=$D/v-s$1
  local args=(--profile quick --seed "$1" --inputs vision --config $D/v-s$1.json)
  [ -f $out/stage.json ] && args=(--resume)
  grep -q '"stage": "done"' $out/stage.json 2>/dev/null && return 0
  teacher_ready "$1" || { echo "$(date -u +%T) v-s$1: its teacher is not ready" >> $D/queue.log; return 0; }
  echo "{\"pipeline\": {\"teacher_from\": \"$D/vp-s$1\"}}" > $D/v-s$1.json
  local left=$(( $(date -u -d "$STOP" +%s) - $(date -u +%s) ))
  [ "$left" -gt 60 ] || return 1  # (timeout 0 would mean no limit)
  echo "$(date -u +%T) start v-s$1 ${args[*]}" >> $D/queue.log
  timeout --signal=INT "$left" /work/main/.venv/bin/flatland-train "${args[@]}" --out $out >> $D/v-s$1.log 2>&1
  rc=$?
  echo "$(date -u +%T) end v-s$1 rc=$rc" >> $D/queue.log
  return $rc
}
lane() { for s in "$@"; do run "$s" || [ "$(date -u +%s)" -lt "$(date -u -d "$STOP" +%s)" ] || return; done; }
lane 3 4 2 & lane 1 0 & wait
