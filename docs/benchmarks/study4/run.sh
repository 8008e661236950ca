#!/usr/bin/env bash
# Study4: the whole controlled study from frozen 56ead80 (fixed valve/knob scenes) on the
# 2-core AMD EPYC of 2026-12-22 (study2/3's folders were lost with the old machine).
# Rerun to continue: finished runs are skipped, partial ones resume from their checkpoints.
# From 2026-12-23 (the machine replaced again, only git kept): frozen 35499ac, whose mopac_core
# and mopac_ros (algorithms, envs, scenes) are byte-identical to 56ead80's and whose study tool
# counts the archived finished runs, copied back into runs/, as done. The valve MPR comparison
# goes first, one seed pair per stage, to 5 seeds.
set -u
# nice applies within a session's autogroup only: lower the whole study's group too
echo 19 > /proc/self/autogroup 2>/dev/null || true
cd /work/frozen/${COMMIT:-35499ac}
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST MUJOCO_GL=egl OMP_NUM_THREADS=1
PY="nice -n 19 /work/main/.venv/bin/python -m mopac_study tasks"
OUT=/work/study4/runs
HAND="--eval-episodes 10 --out $OUT --set rollout_start_states=2000 --set updates_per_step=10 --set mbpo:rollout_start_states=100000 --jobs 2"
OFF="--arm mpr_off=mopac,mpr.enabled=False"
stage() { echo "== $(date -u +%FT%TZ) $*"; $PY "$@" || echo "!! stage failed: $*"; }
for n in 3 4 5; do stage --tasks valve --algos mopac $OFF --seeds $n --steps 5000 $HAND; done
stage --tasks valve --algos mbpo,sac --arm mbpo_r08=mbpo,real_ratio=0.8 --seeds 3 --steps 5000 $HAND
stage --tasks knob --algos mopac $OFF --seeds 3 --steps 5000 $HAND
stage --tasks gaiting --algos mopac $OFF --seeds 3 --steps 10000 $HAND
stage --tasks valve --algos "" --arm mpr_bf16=mopac,mpr.bf16=True --arm mpr_mean=mopac,mpr.mean_model=True --seeds 3 --steps 5000 $HAND
stage --tasks gaiting --algos mbpo,sac --arm mbpo_r08=mbpo,real_ratio=0.8 --seeds 3 --steps 10000 $HAND
stage --tasks Hopper-v5 --algos mopac,mbpo $OFF --seeds 2 --steps 20000 --eval-episodes 10 --out $OUT --jobs 2
stage --tasks valve --algos mopac,mbpo,sac $OFF --arm mbpo_r08=mbpo,real_ratio=0.8 --seeds 5 --steps 5000 $HAND
echo "== $(date -u +%FT%TZ) queue done"
