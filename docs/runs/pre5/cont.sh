#!/usr/bin/env bash
until grep -q "s2 finished" /work/main/runs/pre5/queue.log; do sleep 15; done
kill -CONT 15017 && echo "$(date -u +%FT%T) vp-s0 continued (SIGCONT)" >> /work/main/runs/pre5/queue.log
