#!/usr/bin/env bash
# Pre-registration 29: ways home with a loop left out. `bash pre29.sh vp` runs seed 4 with the one
# command (vision + proprio), `bash pre29.sh state` seed 26 with --inputs state, `bash pre29.sh
# vision` seed 4's vision student from the vp run's teacher (`pipeline.teacher_from`), each from the
# worktree of the plan's commit (/work/exp/pre29), stopped (Ctrl-C) at $STOP and resumed by running
# the script again.
cd /work/main
export PYTHONPATH=/work/exp/pre29 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1 OMP_NUM_THREADS=1
D=runs/pre29
STOP=${STOP:-'2026-12-25 13:20'}
mkdir -p $D
case "${1:-vp}" in
  vp) name=vp-s4 args=(--profile quick --seed 4) ;;
  state) name=s-s26 args=(--profile quick --seed 26 --inputs state) ;;
  vision) name=v-s4 args=(--profile quick --seed 4 --inputs vision --config $D/v-s4.json)
    echo "{\"pipeline\": {\"teacher_from\": \"$D/vp-s4\"}}" > $D/v-s4.json ;;
  *) echo "usage: pre29.sh vp|state|vision" >&2; exit 2 ;;
esac
[ -f $D/$name/stage.json ] && args=(--resume)
grep -q '"stage": "done"' $D/$name/stage.json 2>/dev/null && exit 0
left=$(( $(date -u -d "$STOP" +%s) - $(date -u +%s) ))
[ "$left" -gt 60 ] || exit 1
echo "$(date -u +%T) start $name ${args[*]}" >> $D/queue.log
timeout --signal=INT "$left" /work/main/.venv/bin/flatland-train "${args[@]}" --out $D/$name >> $D/$name.log 2>&1
rc=$?
echo "$(date -u +%T) end $name rc=$rc" >> $D/queue.log
exit $rc
