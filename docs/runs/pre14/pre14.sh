#!/usr/bin/env bash
# Copies of current run directories (runs/pre14/NAME) resumed with more DAgger stages and patience 2;
# two processes, one per core, take the runs in the listed order (a run is claimed by creating its
# claim folder).
cd /work/main
export PYTHONPATH=/work/exp/pre14 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1
T=/work/main/.venv/bin/flatland-train
D=runs/pre14
mkdir -p $D/claims
echo '{"pipeline": {"distill_stages": 6, "distill_patience": 2}}' > $D/patience2.json
queue() {
  for name in v-s1 vp-s4 v-s4 v-s2 vp-s3 v-s0 v-s3 vp-s1; do
    mkdir "$D/claims/$name" 2> /dev/null || continue
    echo "$(date -u +%T) start $name" >> $D/queue.log
    $T --resume --out $D/$name --config $D/patience2.json > $D/$name.log 2>&1
    echo "$(date -u +%T) end $name rc=$?" >> $D/queue.log
  done
}
queue &
sleep 2
queue &
wait
