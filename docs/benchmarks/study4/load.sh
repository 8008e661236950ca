#!/usr/bin/env bash
while true; do echo "$(date -u +%FT%TZ) $(cut -d' ' -f1-3 /proc/loadavg)" >> /work/study4/load.log; sleep 300; done
