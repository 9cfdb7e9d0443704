#!/usr/bin/env bash
# Create .venv inside the checkout (once) and install the package with its dev tools and Ray Tune
# (the sweep extra: flatland-sweep and its tests).
# Torch goes first, pinned to the CPU wheel this machine keeps on disk: an unpinned torch
# would pull a multi-GB CUDA build.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3.11}
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --disable-pip-version-check "torch==2.13.0"
.venv/bin/python -m pip install --quiet --disable-pip-version-check -e ".[dev,sweep]"
