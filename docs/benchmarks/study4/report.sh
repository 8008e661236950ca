#!/usr/bin/env bash
# study4's summary: final evaluations of the finished runs in /work/study4/runs (hand tasks),
# /work/study4/hopper (Hopper-v5 at its presets) and /work/study4/horizon1 (gaiting at horizon 1),
# their archive into the repo (docs/benchmarks/study4, its hopper/ and horizon1/ folders) with the
# load log, and the tables and curves built again from that archive alone
echo 19 > /proc/self/autogroup 2>/dev/null || true
cd /work/main
export MUJOCO_GL=egl OMP_NUM_THREADS=1
STUDY="nice -n 19 .venv/bin/python -m mopac_study tasks --eval-episodes 10 --summary-only"
HAND_SETS="--set rollout_start_states=2000 --set updates_per_step=10 --set mbpo:rollout_start_states=100000"
hand() {
  $STUDY --tasks valve,knob,gaiting --algos mopac,mbpo,sac --arm mpr_off=mopac,mpr.enabled=False \
    --arm mbpo_r08=mbpo,real_ratio=0.8 --arm mpr_bf16=mopac,mpr.bf16=True \
    --arm mpr_mean=mopac,mpr.mean_model=True --arm mpr_s02=mopac,mpr.noise_std=0.2 \
    --arm mpr_unclipped=mopac,mpr.mean_before_clip=True \
    --arm mpr_opt=mopac,mpr.mean_model=True,mpr.temperature=0.01 \
    --arm mpr_feedback=mopac,mpr.feedback=True --arm mpr_k1=mopac,mpr.num_samples=1 \
    --arm mpr_release=mopac,mpr.release_replay=True --arm mpr_t01=mopac,mpr.temperature=0.1 \
    --seeds 8 --steps valve=5000,knob=5000,gaiting=10000 $HAND_SETS "$@"
}
hopper() {
  $STUDY --tasks Hopper-v5 --algos mopac,mbpo --arm mpr_off=mopac,mpr.enabled=False \
    --arm mpr_release=mopac,mpr.release_replay=True --arm mpr_t01=mopac,mpr.temperature=0.1 --arm mpr_k20=mopac,mpr.num_samples=20 \
    --arm mpr_s02=mopac,mpr.noise_std=0.2 --seeds 3 --steps 20000 --threshold Hopper-v5=1000 \
    --window Hopper-v5=10000:20000 "$@"
}
horizon1() {  # gaiting's MoPAC and MPR-off at a fixed horizon of 1 (the second ablation's horizon)
  $STUDY --tasks gaiting --algos mopac --arm mpr_off=mopac,mpr.enabled=False --seeds 3 \
    --steps 10000 $HAND_SETS --set "rollout_horizon=(1,1,1,1)" "$@"
}
hand --out /work/study4/runs --archive docs/benchmarks/study4
[ -d /work/study4/hopper ] && hopper --out /work/study4/hopper --archive docs/benchmarks/study4/hopper
[ -d /work/study4/horizon1 ] && horizon1 --out /work/study4/horizon1 --archive docs/benchmarks/study4/horizon1
# the load beside the runs, one file per session's machine (every 5 minutes, by load.sh), named
# by its first line's time (several machines came on one day; load_DAY.log: the first of a day)
cp /work/study4/load.log "docs/benchmarks/study4/load_$(head -c 16 /work/study4/load.log | tr -d :).log"
hand --out docs/benchmarks/study4
[ -d docs/benchmarks/study4/hopper ] && hopper --out docs/benchmarks/study4/hopper
[ -d docs/benchmarks/study4/horizon1 ] && horizon1 --out docs/benchmarks/study4/horizon1
exit 0
