#!/usr/bin/env bash
# Set everything up, lint, then run the whole test suite (FLATLAND_SLOW=0 skips the slow tests).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export SDL_VIDEODRIVER=dummy
.venv/bin/ruff check .
.venv/bin/ruff format --check .
export FLATLAND_SLOW=${FLATLAND_SLOW:-1}
.venv/bin/python -m pytest "$@"
