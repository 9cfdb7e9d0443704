#!/usr/bin/env bash
until [ "$(date -u +%H%M)" -ge 2115 ]; do sleep 30; done
pkill -TERM -f "flatland-train --profile quick --seed" && echo "$(date -u +%FT%T) runs stopped by the 21:15 clock rule" >> /work/main/runs/pre5/queue.log
