#!/usr/bin/env bash
# wait_lane.sh LANE PID: restart lane LANE (a or b) of run.sh once its running python (PID) has
# exited; finished runs are skipped, so the lane goes on from the stage after it with run.sh as
# it now reads
while kill -0 "$2" 2>/dev/null; do sleep 15; done
cd /work/study4 && STEPS=lanes LANES="$1" exec ./run.sh
