#!/usr/bin/env bash
# Set everything up, then the main job: the unattended pipeline with state workers on pymunk,
# its success on 100 test layouts, and a GIF of the learned agent.
#   bash scripts/run.sh [OUT]        (default runs/main; run it again to resume or re-show)
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1
out=${1:-runs/main}
if [ -f "$out/stage.json" ]; then
  .venv/bin/flatland-train --resume --out "$out"
else
  .venv/bin/flatland-train --profile quick --inputs state --seed 3 --out "$out"
fi
.venv/bin/flatland-play --agent "$out" --render gif --episodes 3 --out "$out-play"
echo "the learned agent: $out-play/episode_0.gif (three test layouts: $out-play/report.json)"
