#!/usr/bin/env bash
# Regenerate the generated part of docs/results.md from the pre-registered runs
# (docs/preregistration.md): the per-seed table from what each run recorded, flatland-eval of the
# runs into docs/eval/preregistered/ (tables, reward curves, film strips, GIFs), and the document =
# docs/results_intro.md (hand-written, edit that) + one section per eval folder.
#
#   bash scripts/results.sh [RUNS=runs/pre] [EPISODES=100]
set -euo pipefail
cd "$(dirname "$0")/.."
for arg in "$@"; do
  case "$arg" in
    RUNS=* | EPISODES=*) export "${arg?}" ;;
    *) echo "error: unknown argument '$arg'; pass RUNS=DIR or EPISODES=N" >&2; exit 2 ;;
  esac
done
RUNS=${RUNS:-runs/pre}
EPISODES=${EPISODES:-100}
case "$EPISODES" in '' | *[!0-9]*) echo "error: EPISODES must be a positive integer, got '$EPISODES'" >&2; exit 2 ;; esac
export SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1
PYTHON=${PYTHON:-.venv/bin/python}
shopt -s nullglob
runs=("$RUNS"/vp-s* "$RUNS"/v-s*)
dirs=()
for run in "${runs[@]}"; do [ -d "$run" ] && dirs+=("$run"); done
if [ ${#dirs[@]} -eq 0 ]; then echo "error: no run directories under $RUNS" >&2; exit 2; fi
out=docs/eval/preregistered
mkdir -p "$out"
"$PYTHON" -m flatland_tools.report.seeds "${dirs[@]}" --out "$out/seeds.md"
finished=()
for run in "${dirs[@]}"; do [ -f "$run/eval.json" ] && finished+=("$run"); done
.venv/bin/flatland-eval "${finished[@]}" --no-per-run --episodes "$EPISODES" --out "$out"
"$PYTHON" -m flatland_tools.report.results_doc --intro docs/results_intro.md --evals docs/eval --out docs/results.md
