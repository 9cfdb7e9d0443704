#!/usr/bin/env bash
# Each pre-registration 14 run, once it has ended, on the rule's 200 validation layouts
# (1,000,000,050 + i), first-failure-ends, at nice 10: runs/pre14/rule-after-NAME.
cd /work/main
export SDL_VIDEODRIVER=dummy OMP_NUM_THREADS=1 PYTHONPATH=/work/exp/pre14
names="v-s1 vp-s4 v-s4 v-s2 vp-s3 v-s0 v-s3 vp-s1"
while true; do
  left=0
  for n in $names; do
    [ -d runs/pre14/rule-after-$n ] && continue
    left=1
    grep -q "end $n " runs/pre14/queue.log 2>/dev/null || continue
    nice -n 10 /work/main/.venv/bin/flatland-eval runs/pre14/$n --seed 1000000050 --episodes 200 --no-baselines \
      --out runs/pre14/rule-after-$n > runs/pre14/rule-after-$n.log 2>&1
  done
  [ $left = 0 ] && break
  sleep 60
done
