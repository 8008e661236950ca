#!/usr/bin/env bash
# Study4 on a fresh machine (only the repository kept): the frozen worktree, /work/study4 with
# these scripts, the archived finished runs put back into runs/ (the study tool counts them as
# done, so only what is missing is trained), then the queue and the load log, in the background.
# Run from the main checkout after `make install`: docs/benchmarks/study4/setup.sh
set -eu
cd /work/main
for FREEZE in cd29301 763c504 d6ca054; do  # the freezes the stages of run.sh run from
  [ -d /work/frozen/$FREEZE ] || git worktree add --detach /work/frozen/$FREEZE $FREEZE
done
mkdir -p /work/study4/runs
cp docs/benchmarks/study4/{run.sh,report.sh,load.sh,wait_lane.sh} /work/study4/
# the hand runs' archive is study4/TASK/..., the Hopper runs' study4/hopper/Hopper-v5/..., the
# horizon-1 gaiting runs' study4/horizon1/gaiting/...
(cd docs/benchmarks/study4 && find . -name eval_final.json -printf '%h\n') | while read -r run; do
  case $run in ./superseded/*) continue ;; ./hopper/* | ./horizon1/*) dest=/work/study4/$run ;;
    *) dest=/work/study4/runs/$run ;; esac
  [ -e "$dest" ] || { mkdir -p "$dest"
    cp docs/benchmarks/study4/"$run"/* "$dest/"; }  # the archive holds the RECORD only
done
cd /work/study4
nohup setsid ./run.sh >> study.log 2>&1 &
nohup setsid ./load.sh > /dev/null 2>&1 &
echo "study4 started: tail -f /work/study4/study.log"
