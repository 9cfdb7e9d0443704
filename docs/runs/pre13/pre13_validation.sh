#!/usr/bin/env bash
# Pre-registration 13, validation: the ten current agents on the pipeline's 50 validation layouts,
# with --retries 0 and --retries 10; one process per input mode (2 cores).
set -u
cd "$(dirname "$0")/../../.."
export SDL_VIDEODRIVER=dummy OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
EVAL=.venv/bin/flatland-eval
for mode in vp v; do
    (
        runs=(runs/pre8/$mode-s0 runs/pre10/$mode-s1 runs/pre8/$mode-s2 runs/pre8/$mode-s3 runs/pre8/$mode-s4)
        for r in 0 10; do
            echo "$(date -u +%T) start $mode retries $r"
            $EVAL "${runs[@]}" --seed 1000000000 --episodes 50 --no-baselines --retries $r \
                --out runs/pre13/val-$mode-r$r > runs/pre13/val-$mode-r$r.log 2>&1
            echo "$(date -u +%T) end $mode retries $r rc=$?"
        done
    ) >> runs/pre13/queue.log 2>&1 &
done
wait
