#!/usr/bin/env bash
# Pre-registration 30: seeds 0-4 with the one command of today's code (loop cuts), two at a time on
# the 2 cores (lanes 3 -> 0 -> 4 and 1 -> 2), stopped at $STOP (first: 13:38 UTC on 2026-12-25).
# `bash pre30.sh` runs the vision + proprio runs; `bash pre30.sh vision` the vision students from
# their state teachers (`pipeline.teacher_from`), each once its teacher's run is past practice, one
# after another (3, 1, 0, 2, 4). Run again to go on: a run with a run directory resumes.
cd /work/main
export PYTHONPATH=/work/exp/pre30 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1 OMP_NUM_THREADS=1
D=runs/pre30
STOP=${STOP:-'2026-12-25 13:38'}
KIND=${1:-vp}
mkdir -p $D
teacher_ready() {  # the vp run of seed $1 is past practice (its teacher.pt is final)
  python3 -c "import json, sys; sys.exit(json.load(open('$D/vp-s$1/stage.json'))['stage'] not in ('distill', 'evaluate', 'done'))" 2>/dev/null
}
run() {  # run SEED: start or resume $KIND-sSEED until it is done or the clock stops it
  local name=$KIND-s$1 args=(--profile quick --seed "$1")
  local out=$D/$name
  if [ "$KIND" = v ] || [ "$KIND" = vision ]; then
    name=v-s$1 out=$D/v-s$1
    teacher_ready "$1" || { echo "$(date -u +%T) $name: its teacher is not ready" >> $D/queue.log; return 0; }
    echo "{\"pipeline\": {\"teacher_from\": \"$D/vp-s$1\"}}" > $D/$name.json
    args+=(--inputs vision --config $D/$name.json)
  fi
  [ -f $out/stage.json ] && args=(--resume)
  grep -q '"stage": "done"' $out/stage.json 2>/dev/null && return 0
  local left=$(( $(date -u -d "$STOP" +%s) - $(date -u +%s) ))
  [ "$left" -gt 60 ] || return 1  # (timeout 0 would mean no limit)
  echo "$(date -u +%T) start $name ${args[*]}" >> $D/queue.log
  timeout --signal=INT "$left" /work/main/.venv/bin/flatland-train "${args[@]}" --out $out >> $D/$name.log 2>&1
  rc=$?
  echo "$(date -u +%T) end $name rc=$rc" >> $D/queue.log
  return $rc
}
lane() { for s in "$@"; do run "$s" || [ "$(date -u +%s)" -lt "$(date -u -d "$STOP" +%s)" ] || return; done; }
if [ "$KIND" = vision ]; then
  lane 3 1 0 2 4
else
  lane 3 0 4 & lane 1 2 & wait
fi
