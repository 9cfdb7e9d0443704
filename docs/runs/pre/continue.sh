#!/usr/bin/env bash
# After the environment restart of 2026-12-16 ~22:50 UTC: resume the two killed v+p runs (same frozen
# code b25bdb0, same settings, --resume), then the vision runs of every seed, two at a time.
set -uo pipefail
export SDL_VIDEODRIVER=dummy PYTHONPATH=/work/exp/b25bdb0
BIN=/work/main/.venv/bin
out=/work/main/runs/pre
job() {
  case $1 in
    vp*) s=${1#vp}; "$BIN/flatland-train" --resume --out "$out/vp-s$s" >> "$out/vp-s$s.log" 2>&1 ;;
    v*) s=${1#v}; printf '{"pipeline": {"teacher_from": "%s"}}\n' "$out/vp-s$s" > "$out/v-s$s.json"
        "$BIN/flatland-train" --profile quick --seed "$s" --inputs vision --config "$out/v-s$s.json" \
          --out "$out/v-s$s" > "$out/v-s$s.log" 2>&1 ;;
  esac
  echo "$(date -u +%FT%T) $1 exit $?" >> "$out/continue.log"
}
export -f job; export BIN out
printf '%s\n' vp3 vp4 v2 v0 v3 v1 v4 | xargs -P 2 -I{} bash -c 'job {}'
