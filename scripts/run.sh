#!/usr/bin/env bash
# Set everything up, then run the main job: a short hierarchical training run on pymunk from pixels
# (12 manager decisions of the quick profile, ~15 min on 2 cores),
# evaluated, with its report in runs/quick/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export SDL_VIDEODRIVER=dummy
.venv/bin/flatland-train --backend pymunk --profile quick --iterations 12 --out runs/quick "$@"
