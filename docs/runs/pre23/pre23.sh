#!/usr/bin/env bash
# Pre-registration 23: state teachers of seeds 20, 22-25 with practice at learning rate 3e-4.
# Two lanes, one core each; every run is stopped at 03:45 UTC if not done; then the rule's evaluation.
cd /work/main
export PYTHONPATH=/work/exp/pre23 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1 OMP_NUM_THREADS=1
D=runs/pre23
mkdir -p $D
run() {  # run SEED
  echo "$(date -u +%T) start lr-s$1" >> $D/queue.log
  timeout --signal=INT $(( $(date -u -d '2026-12-25 03:45' +%s) - $(date -u +%s) )) \
    /work/main/.venv/bin/flatland-train --profile quick --seed "$1" --inputs state \
    --config docs/runs/pre23/practice3e-4.json --out $D/lr-s$1 > $D/lr-s$1.log 2>&1
  rc=$?
  echo "$(date -u +%T) end lr-s$1 rc=$rc" >> $D/queue.log
}
{ run 22; run 24; run 23; } &
{ run 25; run 20; } &
wait
bash docs/runs/pre23/rule_eval.sh base $D/base-s20 $D/base-s22 $D/base-s23 $D/base-s24 $D/base-s25 &
bash docs/runs/pre23/rule_eval.sh lr $D/lr-s20 $D/lr-s22 $D/lr-s23 $D/lr-s24 $D/lr-s25 &
wait
echo "$(date -u +%T) done" >> $D/queue.log
