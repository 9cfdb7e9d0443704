#!/usr/bin/env bash
# Set everything up, then run the test suite (slow tests only with FLATLAND_SLOW=1).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export SDL_VIDEODRIVER=dummy
.venv/bin/ruff check .
.venv/bin/python -m pytest "$@"
