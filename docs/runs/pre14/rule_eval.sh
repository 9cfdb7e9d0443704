#!/usr/bin/env bash
# rule_eval.sh WHEN DIR...: the agents of DIR... on the rule's 200 validation layouts
# (1,000,000,050 + i), first-failure-ends; tables into runs/pre14/rule-WHEN-{vp,v}.
set -u
cd /work/main
export SDL_VIDEODRIVER=dummy OMP_NUM_THREADS=1 PYTHONPATH=/work/exp/pre14
when=$1; shift
vp=(); v=()
for d in "$@"; do case $(basename "$d") in vp-*) vp+=("$d");; *) v+=("$d");; esac; done
for mode in vp v; do
    eval "list=(\"\${$mode[@]}\")"
    /work/main/.venv/bin/flatland-eval "${list[@]}" --seed 1000000050 --episodes 200 --no-baselines \
        --out runs/pre14/rule-$when-$mode > runs/pre14/rule-$when-$mode.log 2>&1 &
done
wait
