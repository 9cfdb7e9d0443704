#!/usr/bin/env bash
# pixel students of pre-registration 5's teachers: vp runs in the order the teachers finished, then vision runs
set -u
out=/work/main/runs/pre5; cd /work/exp/pre5
started=" vp-s0 "
running() { pgrep -f "flatland-train --profile quick --seed $1" > /dev/null; }
state_alive() { pgrep -f -- "--inputs state" > /dev/null; }
pixel_count() { pgrep -fc -- "--inputs vision" || true; }
launch() {  # launch TAG SEED INPUTS
  echo "{\"pipeline\": {\"teacher_from\": \"$out/s$2\"}}" > $out/$1.json
  echo "$(date -u +%FT%T) $1 start" >> $out/queue.log
  ( PYTHONPATH=$PWD SDL_VIDEODRIVER=dummy /work/main/.venv/bin/flatland-train --profile quick --seed $2 --inputs $3 \
      --config $out/$1.json --out $out/$1 > $out/$1.log 2>&1
    echo "$(date -u +%FT%T) $1 finished rc=$?" >> $out/queue.log ) &
  started="$started$1 "
}
while :; do
  now=$(date -u +%H%M); [ "$now" -ge 2050 ] && break
  order=$(grep -oE "s[0-9] finished rc=0" $out/queue.log | cut -c2)
  all_done=$(grep -cE "^.* s[0-9] finished" $out/queue.log)
  cap=2; state_alive && cap=1
  next=""
  for s in $order; do case "$started" in *" vp-s$s "*) ;; *) next="vp-s$s:$s:vision+proprio"; break;; esac; done
  if [ -z "$next" ] && [ "$all_done" -ge 5 ]; then
    for s in $order; do case "$started" in *" v-s$s "*) ;; *) next="v-s$s:$s:vision"; break;; esac; done
  fi
  [ -z "$next" ] && [ "$all_done" -ge 5 ] && [ "$(echo $started | wc -w)" -ge 10 ] && break
  if [ -n "$next" ] && [ "$(pixel_count)" -lt "$cap" ]; then IFS=: read tag seed inputs <<< "$next"; launch $tag $seed $inputs; fi
  sleep 30
done
echo "$(date -u +%FT%T) pixel queue closed (started:$started)" >> $out/queue.log
wait
