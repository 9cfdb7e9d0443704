#!/usr/bin/env bash
# Pre-registration 17: seed 20's state teacher distilled in float32 and bfloat16 (one process per
# core); pair 2 (vision) starts only if pair 1 (vision + proprio) ended before 22:05 UTC. Then the
# rule's 200 validation layouts for every finished arm.
cd /work/main
export PYTHONPATH=/work/exp/pre17 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1 OMP_NUM_THREADS=1
T=/work/main/.venv/bin/flatland-train
E=/work/main/.venv/bin/flatland-eval
D=runs/pre17
mkdir -p $D
arm() {  # arm PRECISION INPUTS NAME
  echo "{\"pipeline\": {\"teacher_from\": \"runs/pre15/vp-s20\", \"distill_precision\": \"$1\"}}" > $D/$3.json
  echo "$(date -u +%T) start $3" >> $D/queue.log
  $T --profile quick --seed 20 --inputs "$2" --config $D/$3.json --out $D/$3 > $D/$3.log 2>&1
  rc=$?
  echo "$(date -u +%T) end $3 rc=$rc" >> $D/queue.log
}
rule_eval() {  # rule_eval NAME
  $E $D/$1 --seed 1000000050 --episodes 200 --no-baselines --out $D/rule-$1 > $D/rule-$1.log 2>&1
  rc=$?
  echo "$(date -u +%T) rule eval $1 rc=$rc" >> $D/queue.log
}
arm float32 vision+proprio f32-vp & arm bfloat16 vision+proprio bf16-vp & wait
if [ "$(date -u +%H%M)" -lt 2205 ]; then
  (arm float32 vision f32-v; rule_eval f32-vp) & (arm bfloat16 vision bf16-v; rule_eval bf16-vp) & wait
  rule_eval f32-v & rule_eval bf16-v & wait
else
  rule_eval f32-vp & rule_eval bf16-vp & wait
fi
echo "$(date -u +%T) done" >> $D/queue.log
