#!/usr/bin/env bash
# Copy each pre15 vision + proprio run directory once its first DAgger stage is saved (stage.json:
# distill, phase stages 1), without its writer's lock (the copy has no writer yet).
cd /work/main
mkdir -p runs/pre16
while true; do
  for name in vp-s20 vp-s21; do
    src=runs/pre15/$name; dst=runs/pre16/$name-stage1
    [ -d "$dst" ] && continue
    [ -f "$src/stage.json" ] || continue
    if python3 -c "
import json,sys; s=json.load(open('$src/stage.json'))
sys.exit(0 if s['stage']=='distill' and s['phase'].get('stages')==1 else 1)"; then
      sleep 5; cp -r "$src" "$dst.tmp" && rm -f "$dst.tmp/.lock" && mv "$dst.tmp" "$dst"; echo "$(date -u +%T) copied $name" >> runs/pre16/snap.log
    fi
  done
  sleep 15
done
