#!/usr/bin/env bash
# Pre-registration 15: the one command on seeds 20 and 21 (one process per core); a seed's vision
# run reuses its teacher and starts only if its vision + proprio run ended before 19:20 UTC.
cd /work/main
export PYTHONPATH=/work/exp/pre15 SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1
T=/work/main/.venv/bin/flatland-train
D=runs/pre15
mkdir -p $D
seed() {
  s=$1
  echo "$(date -u +%T) start vp-s$s" >> $D/queue.log
  $T --profile quick --seed "$s" --out $D/vp-s$s > $D/vp-s$s.log 2>&1
  echo "$(date -u +%T) end vp-s$s rc=$?" >> $D/queue.log
  if [ "$(date -u +%H%M)" -lt 1920 ]; then
    echo "{\"pipeline\": {\"teacher_from\": \"$D/vp-s$s\"}}" > $D/v-s$s.json
    echo "$(date -u +%T) start v-s$s" >> $D/queue.log
    $T --profile quick --seed "$s" --inputs vision --config $D/v-s$s.json --out $D/v-s$s > $D/v-s$s.log 2>&1
    echo "$(date -u +%T) end v-s$s rc=$?" >> $D/queue.log
  fi
}
seed 20 &
seed 21 &
wait
