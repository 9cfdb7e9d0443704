#!/usr/bin/env bash
# issue 19: the state pipeline per seed after 98df61b, one seed after the other (as the sweep benchmark's sequential phase at 62a6f3d)
cd /work/main
export SDL_VIDEODRIVER=dummy
for s in 1 3; do
  start=$(date +%s.%N)
  .venv/bin/flatland-train --profile quick --inputs state --seed $s --out runs/after/s$s > runs/after/s$s.log 2>&1
  code=$?
  end=$(date +%s.%N)
  echo "s$s exit $code process_wall_s $(echo "$end - $start" | bc)" >> runs/after/times.txt
done
