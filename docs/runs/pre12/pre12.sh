#!/usr/bin/env bash
# Pixel-student runs that reuse existing teachers (pipeline.teacher_from): two processes, one per
# core, take the runs in the listed order (a run is claimed by creating its claim folder).
cd /work/main
export PYTHONPATH=/work/exp/pre12 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1
T=/work/main/.venv/bin/flatland-train
D=runs/pre12
mkdir -p $D/claims
RUNS="vp-s1:1:runs/pre10/vp-s1 vp-s4:4:runs/pre10/s4 vp-s0:0:runs/pre10/s0 vp-s3:3:runs/pre8/vp-s3 vp-s2:2:runs/pre8/vp-s2"
queue() {
  for entry in $RUNS; do
    IFS=: read -r name seed teacher <<< "$entry"
    mkdir "$D/claims/$name" 2> /dev/null || continue
    echo "{\"pipeline\": {\"teacher_from\": \"$teacher\"}}" > $D/$name.json
    echo "$(date -u +%T) start $name" >> $D/queue.log
    $T --profile quick --seed "$seed" --inputs vision+proprio --config $D/$name.json --out $D/$name > $D/$name.log 2>&1
    echo "$(date -u +%T) end $name rc=$?" >> $D/queue.log
  done
}
queue &
sleep 2
queue &
wait
