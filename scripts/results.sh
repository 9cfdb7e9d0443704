#!/usr/bin/env bash
# Regenerate the generated part of docs/results.md: flatland-eval of the trained runs into
# docs/eval/<name>/, then docs/results.md = docs/results_intro.md (hand-written, edit that) + one
# section per eval folder (flatland_tools/report/results_doc.py).
#
#   bash scripts/results.sh [NAME=VALUE ...]        e.g.  bash scripts/results.sh EPISODES=20
#
# NAME (also read from the environment):
#   RUNS_VP   hierarchical runs, vision+proprio, trained on pymunk (default runs/quick-vision_proprio-s{0,1,2})
#   RUNS_V    hierarchical runs, vision only, trained on pymunk    (default runs/quick-vision-s{0,1,2})
#   RUNS_S    hierarchical runs, state input (the distillation teachers) (default runs/quick-state-s{1,2})
#   FLAT_RUN  flat PPO baseline run (flatland-train --baseline flat) (default runs/flat-quick-vision_proprio-s0)
#   FT_RUN    a run fine-tuned on PyBullet (flatland-train --backend pybullet --init-from RUN)
#             (default runs/quick-vision_proprio-s0-ft-pybullet)
#   EPISODES  evaluation episodes per agent (default 100)
#
# Evaluations (docs/eval/<name>/):
#   pymunk                        RUNS_VP RUNS_V RUNS_S + FLAT_RUN on pymunk, with the oracle and random rows
#   pybullet-zero-shot-schematic  the same runs on pybullet, schematic camera (zero-shot transfer)
#   pybullet-zero-shot-native     the same runs on pybullet, PyBullet's own camera
#   pybullet-finetuned            FT_RUN on pybullet
# Run directories that do not exist are skipped; an evaluation left with none is skipped too (an
# earlier docs/eval/<name>/ is kept, else the document says "not run"). A failed evaluation keeps the
# earlier folder, and the script exits 1 after rebuilding the document. With EPISODES=100 and pixel
# runs this takes hours on 2 CPU cores.
set -euo pipefail
cd "$(dirname "$0")/.."

usage="pass NAME=VALUE with NAME one of RUNS_VP RUNS_V RUNS_S FLAT_RUN FT_RUN EPISODES"
for arg in "$@"; do
  case "$arg" in
    RUNS_VP=* | RUNS_V=* | RUNS_S=* | FLAT_RUN=* | FT_RUN=* | EPISODES=*) export "${arg?}" ;;
    *) echo "error: unknown argument '$arg'; $usage" >&2; exit 2 ;;
  esac
done
RUNS_VP=${RUNS_VP-runs/quick-vision_proprio-s0 runs/quick-vision_proprio-s1 runs/quick-vision_proprio-s2}
RUNS_V=${RUNS_V-runs/quick-vision-s0 runs/quick-vision-s1 runs/quick-vision-s2}
RUNS_S=${RUNS_S-runs/quick-state-s1 runs/quick-state-s2}
FLAT_RUN=${FLAT_RUN-runs/flat-quick-vision_proprio-s0}
FT_RUN=${FT_RUN-runs/quick-vision_proprio-s0-ft-pybullet}
EPISODES=${EPISODES:-100}
case "$EPISODES" in
  '' | *[!0-9]*) echo "error: EPISODES must be a positive integer, got '$EPISODES'" >&2; exit 2 ;;
esac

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
  echo "== $name: flatland-eval ${runs[*]} ${flags[*]} --episodes $EPISODES --out $out"
  if "$FLATLAND_EVAL" "${runs[@]}" "${flags[@]}" --episodes "$EPISODES" --out "$out"; then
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
mapfile -t finetuned < <(existing $FT_RUN)

evaluate pymunk "${trained[@]}" -- --backend pymunk
evaluate pybullet-zero-shot-schematic "${trained[@]}" -- --backend pybullet --camera schematic
evaluate pybullet-zero-shot-native "${trained[@]}" -- --backend pybullet --camera native
evaluate pybullet-finetuned "${finetuned[@]}" -- --backend pybullet

"$PYTHON" -m flatland_tools.report.results_doc --intro docs/results_intro.md --evals "$EVAL_DIR" --out docs/results.md
exit $failed
