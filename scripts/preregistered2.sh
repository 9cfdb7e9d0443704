#!/usr/bin/env bash
# Pre-registration 2 of docs/preregistration.md: for every seed the vision + proprio pipeline and the
# vision pipeline reusing its state teacher, two runs at a time (one core each); a vision run waits
# until its seed's teacher stages are finished.
#   bash scripts/preregistered2.sh RUNS_DIR [SEED ...]      (default seeds 4 0 3 1 2, in that order)
# BIN (default .venv/bin of this checkout) holds flatland-train; run a frozen copy of the code (git
# worktree) with the main checkout's virtual environment, e.g.
#   BIN=/work/main/.venv/bin bash /work/exp/COMMIT/scripts/preregistered2.sh /work/main/runs/pre2
set -euo pipefail
cd "$(dirname "$0")/.."
export BIN=${BIN:-$PWD/.venv/bin}
export PYTHONPATH=$PWD  # this checkout's code, even with another checkout's virtual environment
export SDL_VIDEODRIVER=dummy
out=${1:?usage: scripts/preregistered2.sh RUNS_DIR [SEED ...]}
shift
seeds=${*:-4 0 3 1 2}
mkdir -p "$out"
job() {  # vpS: vision + proprio of seed S; vS: vision of seed S with vpS's teacher
  local s=${1#vp}
  if [[ $1 == vp* ]]; then
    "$BIN/flatland-train" --profile quick --seed "$s" --out "$out/vp-s$s" > "$out/vp-s$s.log" 2>&1 || true
  else
    s=${1#v}
    until "$BIN/python" -c "import json,sys; f=json.load(open(sys.argv[1]))['finished']; sys.exit('practice' not in f)" \
      "$out/vp-s$s/stage.json" 2>/dev/null; do
      sleep 30
    done
    printf '{"pipeline": {"teacher_from": "%s"}}\n' "$out/vp-s$s" > "$out/v-s$s.json"
    "$BIN/flatland-train" --profile quick --seed "$s" --inputs vision --config "$out/v-s$s.json" \
      --out "$out/v-s$s" > "$out/v-s$s.log" 2>&1 || true
  fi
  echo "$(date -u +%FT%T) $1 finished" >> "$out/queue.log"
}
export -f job
export out
queue=()
set -- $seeds
while (($#)); do  # vp of two seeds, then their vision runs, and so on
  queue+=("vp$1"); [[ $# -ge 2 ]] && queue+=("vp$2")
  queue+=("v$1"); [[ $# -ge 2 ]] && queue+=("v$2")
  shift; (($#)) && shift
done
printf '%s\n' "${queue[@]}" | xargs -P 2 -I{} bash -c 'job {}'
