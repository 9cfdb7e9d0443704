#!/usr/bin/env bash
# Pre-registrations 15 and 16's clock: at 20:15 UTC every flatland-train still going is stopped.
while [ "$(date -u +%H%M)" -lt 2015 ]; do sleep 30; done
pkill -INT -f "bin/flatland-train" && echo "$(date -u +%T) stopped the runs still going" >> /work/main/runs/stop.log
