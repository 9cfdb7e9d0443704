#!/usr/bin/env bash
# stops any pre-registration 3 run still going at 16:10 UTC
until [ "$(date -u +%H%M)" -ge 1610 ]; do sleep 30; done
pkill -TERM -f "runs/pre3/" && echo "$(date -u +%FT%T) watchdog stopped the runs still going" >> /work/main/runs/pre3/queue.log
