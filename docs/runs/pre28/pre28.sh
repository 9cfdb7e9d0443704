#!/usr/bin/env bash
# Pre-registration 28: pre-registration 27's seed 4 distilled again from its teacher with the walk
# along the plan fixed (worktree of the plan's commit at /work/exp/pre28), then the rule: both
# vision + proprio students on the 200 validation layouts from 1,000,000,050. `bash pre28.sh vision`
# makes seed 4's vision student the same way (reported, not part of the rule). With STOP (a date
# and time, UTC) the run is stopped then (Ctrl-C) and resumes when the script runs again.
cd /work/main
export PYTHONPATH=/work/exp/pre28 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1 OMP_NUM_THREADS=1
D=runs/pre28
KIND=${1:-vp}
mkdir -p $D
name=$KIND-s4 args=(--profile quick --seed 4 --config $D/teacher.json)
[ "$KIND" = vision ] && name=v-s4 args+=(--inputs vision)
echo '{"pipeline": {"teacher_from": "runs/pre27/vp-s4"}}' > $D/teacher.json
[ -f $D/$name/stage.json ] && args=(--resume)
if ! grep -q '"stage": "done"' $D/$name/stage.json 2>/dev/null; then
  echo "$(date -u +%T) start $name ${args[*]}" >> $D/queue.log
  limit=(); [ -n "$STOP" ] && limit=(timeout --signal=INT $(( $(date -u -d "$STOP" +%s) - $(date -u +%s) )))
  "${limit[@]}" /work/main/.venv/bin/flatland-train "${args[@]}" --out $D/$name >> $D/$name.log 2>&1
  rc=$?
  echo "$(date -u +%T) end $name rc=$rc" >> $D/queue.log
fi
rule() {  # rule NAME DIR: the agent of DIR on the rule's 200 validation layouts
  [ -f $D/rule-$1/tables.json ] && return
  /work/main/.venv/bin/flatland-eval "$2" --seed 1000000050 --episodes 200 --no-baselines \
    --out $D/rule-$1 > $D/rule-$1.log 2>&1
  local rc=$?
  echo "$(date -u +%T) rule $1 rc=$rc" >> $D/queue.log
}
if [ "$KIND" = vp ] && grep -q '"stage": "done"' $D/vp-s4/stage.json; then
  rule base runs/pre27/vp-s4
  rule fix $D/vp-s4
fi
