#!/usr/bin/env bash
# Pre-registration 26: state teachers of seeds 20-26 with mask_fruitless_after = 2, two lanes (one
# core each), stopped at $STOP; then the rule's evaluations (both arms, 200 validation layouts).
# Run again to go on: a started run resumes.
cd /work/main
export PYTHONPATH=/work/exp/pre26 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1 OMP_NUM_THREADS=1
D=runs/pre26
STOP=${STOP:-'2026-12-25 07:00'}
mkdir -p $D
run() {  # run SEED
  local out=$D/mask-s$1 args=(--profile quick --seed "$1" --inputs state --config docs/runs/pre26/fruitless2.json)
  [ -f $out/stage.json ] && args=(--resume)
  grep -q '"stage": "done"' $out/stage.json 2>/dev/null && return 0
  local left=$(( $(date -u -d "$STOP" +%s) - $(date -u +%s) ))
  [ "$left" -gt 60 ] || return 1  # (timeout 0 would mean no limit)
  echo "$(date -u +%T) start mask-s$1 ${args[*]}" >> $D/queue.log
  timeout --signal=INT "$left" /work/main/.venv/bin/flatland-train "${args[@]}" --out $out >> $D/mask-s$1.log 2>&1
  rc=$?
  echo "$(date -u +%T) end mask-s$1 rc=$rc" >> $D/queue.log
  return $rc
}
rule() {  # rule NAME DIR...: the agents of DIR... on the rule's 200 validation layouts
  local name=$1; shift
  /work/main/.venv/bin/flatland-eval "$@" --seed 1000000050 --episodes 200 --no-baselines \
    --out $D/rule-$name > $D/rule-$name.log 2>&1
  echo "$(date -u +%T) rule $name rc=$?" >> $D/queue.log
}
# the arm without the change: today's teachers of the seven seeds (the hierarchy's code has not
# changed since pre-registration 10), as run directories runs/pre26/base-sS
for s in 20:pre15/vp-s20/checkpoints/teacher.pt 21:pre15/vp-s21/checkpoints/teacher.pt \
         22:pre18/s-s22/checkpoints/last.pt 23:pre18/s-s23/checkpoints/last.pt \
         24:pre21/vp-s24/checkpoints/teacher.pt 25:pre21/vp-s25/checkpoints/teacher.pt \
         26:pre24/vp-s26/checkpoints/teacher.pt; do
  mkdir -p $D/base-s${s%%:*}/checkpoints
  cp -n runs/${s#*:} $D/base-s${s%%:*}/checkpoints/last.pt
done
{ run 26; run 25; run 23; run 24; } &
{ run 21; run 22; run 20; } &
wait
[ -f $D/rule-base/tables.json ] || rule base $D/base-s2[0-6] &
[ "$(grep -l '"stage": "done"' $D/mask-s2[0-6]/stage.json 2>/dev/null | wc -l)" = 7 ] && rule mask $D/mask-s2[0-6] &
wait
echo "$(date -u +%T) done" >> $D/queue.log
