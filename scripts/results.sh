#!/usr/bin/env bash
# Regenerate the generated part of docs/results.md: flatland-eval of the trained runs into
# docs/eval/<name>/, then docs/results.md = docs/results_intro.md (hand-written, edit that) + one
# section per eval folder (flatland_tools/report/results_doc.py).
#
#   bash scripts/results.sh [NAME=VALUE ...]        e.g.  bash scripts/results.sh EPISODES=20
#
# NAME (also read from the environment):
#   RUNS_VP   hierarchical runs, vision+proprio, on pymunk   (default runs/distilled3-vision_proprio-s1)
#   RUNS_V    hierarchical runs, vision only, on pymunk      (default runs/distilled3-vision-s1)
#   RUNS_S    hierarchical runs, state input (the teachers)  (default runs/quick-state-s1)
#   FLAT_RUN  flat PPO baseline run (flatland-train --baseline flat) (default runs/flat-quick-state-s0)
#   FT_RUN    a run fine-tuned on PyBullet (flatland-train --backend pybullet --init-from RUN)
#             (default runs/quick-state-s1-ft-pybullet)
# How the default runs are made: docs/results_intro.md, section "The whole hierarchy".
#   EPISODES  evaluation episodes per agent (default 100)
#   EPISODES_PYBULLET  the same for the PyBullet evaluations (default: EPISODES)
#
# Evaluations (docs/eval/<name>/):
#   pymunk                        RUNS_VP RUNS_V RUNS_S + FLAT_RUN on pymunk, with the oracle and random rows
#   pybullet-zero-shot-schematic  RUNS_VP RUNS_V RUNS_S on pybullet, schematic camera (zero-shot transfer)
#   pybullet-zero-shot-native     the same, PyBullet's own camera
#   pybullet-finetuned            FT_RUN on pybullet
# Run directories that do not exist are skipped; an evaluation left with none is skipped too (an
# earlier docs/eval/<name>/ is kept, else the document says "not run"). A failed evaluation keeps the
# earlier folder, and the script exits 1 after rebuilding the document. With EPISODES=100 and pixel
# runs this takes hours on 2 CPU cores.
set -euo pipefail
cd "$(dirname "$0")/.."

usage="pass NAME=VALUE with NAME one of RUNS_VP RUNS_V RUNS_S FLAT_RUN FT_RUN EPISODES EPISODES_PYBULLET"
for arg in "$@"; do
  case "$arg" in
    RUNS_VP=* | RUNS_V=* | RUNS_S=* | FLAT_RUN=* | FT_RUN=* | EPISODES=* | EPISODES_PYBULLET=*) export "${arg?}" ;;
    *) echo "error: unknown argument '$arg'; $usage" >&2; exit 2 ;;
  esac
done
RUNS_VP=${RUNS_VP-runs/distilled3-vision_proprio-s1}
RUNS_V=${RUNS_V-runs/distilled3-vision-s1}
RUNS_S=${RUNS_S-runs/quick-state-s1}
FLAT_RUN=${FLAT_RUN-runs/flat-quick-state-s0}
FT_RUN=${FT_RUN-runs/quick-state-s1-ft-pybullet}
EPISODES=${EPISODES:-100}
EPISODES_PYBULLET=${EPISODES_PYBULLET:-$EPISODES}
for value in "$EPISODES" "$EPISODES_PYBULLET"; do
  case "$value" in
    '' | *[!0-9]*) echo "error: EPISODES and EPISODES_PYBULLET must be positive integers, got '$value'" >&2; exit 2 ;;
  esac
done

export SDL_VIDEODRIVER=dummy PYGAME_HIDE_SUPPORT_PROMPT=1
FLATLAND_EVAL=${FLATLAND_EVAL:-.venv/bin/flatland-eval}
PYTHON=${PYTHON:-.venv/bin/python}
EVAL_DIR=docs/eval
failed=0

# existing DIR... : the run directories among DIR... that exist (one a line), a note for the others
existing() {
  local dir
  for dir in "$@"; do
    if [ -d "$dir" ]; then printf '%s\n' "$dir"; else echo "note: skipping missing run directory $dir" >&2; fi
  done
}

# evaluate NAME RUN... -- FLAG... : flatland-eval RUN... FLAG... --out docs/eval/NAME, keeping the
# earlier folder unless it succeeds
evaluate() {
  local name=$1 runs=() flags=()
  shift
  while [ $# -gt 0 ] && [ "$1" != "--" ]; do runs+=("$1"); shift; done
  [ $# -gt 0 ] && shift
  flags=("$@")
  if [ ${#runs[@]} -eq 0 ]; then
    echo "note: $name: no run directory exists; not evaluated" >&2
    return 0
  fi
  local out="$EVAL_DIR/$name" old="$EVAL_DIR/.$name.old"
  rm -rf "$old"
  [ -d "$out" ] && mv "$out" "$old"
  local episodes=$EPISODES
  case " ${flags[*]} " in *" pybullet "*) episodes=$EPISODES_PYBULLET ;; esac
  echo "== $name: flatland-eval ${runs[*]} ${flags[*]} --episodes $episodes --out $out"
  if "$FLATLAND_EVAL" "${runs[@]}" "${flags[@]}" --episodes "$episodes" --out "$out"; then
    rm -rf "$old"
  else
    echo "warning: $name: flatland-eval failed; keeping the earlier results (if any)" >&2
    rm -rf "$out"
    [ -d "$old" ] && mv "$old" "$out"
    failed=1
  fi
}

# word splitting of the run lists is intended (space-separated paths)
# shellcheck disable=SC2086
# (flatland-eval tells flat-baseline runs from hierarchical ones by their checkpoint)
mapfile -t trained < <(existing $RUNS_VP $RUNS_V $RUNS_S $FLAT_RUN)
# the flat policy runs 4,000 steps per failed episode: too slow for PyBullet, so pymunk only
mapfile -t hierarchical < <(existing $RUNS_VP $RUNS_V $RUNS_S)
mapfile -t finetuned < <(existing $FT_RUN)

evaluate pymunk "${trained[@]}" -- --backend pymunk
evaluate pybullet-zero-shot-schematic "${hierarchical[@]}" -- --backend pybullet --camera schematic
evaluate pybullet-zero-shot-native "${hierarchical[@]}" -- --backend pybullet --camera native
evaluate pybullet-finetuned "${finetuned[@]}" -- --backend pybullet

"$PYTHON" -m flatland_tools.report.results_doc --intro docs/results_intro.md --evals "$EVAL_DIR" --out docs/results.md
exit $failed
