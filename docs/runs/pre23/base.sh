#!/usr/bin/env bash
# The arm without the change: the existing teachers of seeds 20, 22-25 as run dirs runs/pre23/base-sS.
cd /work/main
for s in 20:pre15/vp-s20/checkpoints/teacher.pt 22:pre18/s-s22/checkpoints/last.pt \
         23:pre18/s-s23/checkpoints/last.pt 24:pre21/vp-s24/checkpoints/teacher.pt \
         25:pre21/vp-s25/checkpoints/teacher.pt; do
  mkdir -p runs/pre23/base-s${s%%:*}/checkpoints
  cp runs/${s#*:} runs/pre23/base-s${s%%:*}/checkpoints/last.pt
done
