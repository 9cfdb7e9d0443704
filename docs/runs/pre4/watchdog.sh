#!/usr/bin/env bash
until [ "$(date -u +%H%M)" -ge 1815 ]; do sleep 30; done
pkill -TERM -f "flatland-train --profile quick --seed 1" && echo "$(date -u +%FT%T) seed 1 runs stopped by the 18:15 clock rule" >> /work/main/runs/pre4/queue.log
