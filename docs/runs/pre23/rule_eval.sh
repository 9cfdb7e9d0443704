#!/usr/bin/env bash
# rule_eval.sh NAME DIR...: the agents of DIR... on the rule's 200 validation layouts
# (1,000,000,050 + i); tables into runs/pre23/rule-NAME.
set -u
cd /work/main
export SDL_VIDEODRIVER=dummy OMP_NUM_THREADS=1 PYTHONPATH=/work/exp/pre23
name=$1; shift
/work/main/.venv/bin/flatland-eval "$@" --seed 1000000050 --episodes 200 --no-baselines \
    --out runs/pre23/rule-$name > runs/pre23/rule-$name.log 2>&1
echo "$(date -u +%T) rule eval $name rc=$?" >> runs/pre23/queue.log
