#!/usr/bin/env bash
# Study4: the whole controlled study from frozen 56ead80 (fixed valve/knob scenes) on the
# 2-core AMD EPYC of 2026-12-22 (study2/3's folders were lost with the old machine).
# Rerun to continue: finished runs are skipped, partial ones resume from their checkpoints.
# From 2026-12-23 (the machine replaced again, only git kept): frozen 35499ac, whose mopac_core
# and mopac_ros (algorithms, envs, scenes) are byte-identical to 56ead80's and whose study tool
# counts the archived finished runs, copied back into runs/, as done.
# Done so far: valve MoPAC / MPR-off 5 seeds, valve baselines 3 seeds, knob seeds 0-1, Hopper
# MoPAC and MBPO seed 0.
# Two lanes, one core each, every run on one core, and no run in both lanes: lane A takes the
# Hopper runs (~2-2.7 h each at 20k steps) and then the gaiting baselines, lane B the short hand
# runs. Runs stopped at a session's end resume from their checkpoints in the same lane. Lane B's
# first stage (Hopper MPR-off seed 0) finished on 2026-12-23, so lane A's MPR-off stage (seeds
# 0-1) trains seed 1 only and the two lanes never train the same run. From 2026-12-24 lane A runs
# that MPR-off seed before MBPO's seed 1: whether MPR helps on Hopper rests on MoPAC against
# MPR-off; MBPO is the baseline. From 2026-12-24 02:55 UTC (a new machine; MBPO's seed 1 was lost
# with the old one, unfinished) lane A runs the gaiting baselines first: a Hopper run takes 2-3.1 h
# of a core, as long as a session, and is lost with the machine when it does not finish inside
# one. Lane B runs gaiting's MoPAC and MPR-off (an arm the issue asks for) before the
# mean-model arm (a setting of ours, from the valve's MPR analysis), and before the bf16 arm's
# seeds 1-2: this machine (AMD EPYC family 25 model 1, AVX2, no AVX-512) emulates bfloat16, a
# paper-sized MPR took 691 s against 41 s in float32, so a bf16 run costs about twice a float32
# one here, and its question (does bf16 learn as float32 does) only decides the default on CPUs
# with native bfloat16.
# Hopper runs use their presets (none of the hand settings), so they have their own folder.
# From 2026-12-24 03:25 UTC: frozen 5bda6ba, whose gaiting resets run the crane from a random rest
# pose of the apple (before, every gaiting episode began from one state); valve and knob train
# bit-identically to 35499ac's (750 steps of mopac and mbpo on each: every progress.csv value
# but wall time and every checkpoint tensor equal). The gaiting runs of 35499ac are superseded
# (/work/study4/superseded/gaiting_single_start) and gaiting starts again from seed 0.
# From the next start on: frozen cd29301, which adds `mpr.release_replay` (the Hopper arm
# mpr_release) and trains bit-identically to 5bda6ba at every other setting (the same 750-step
# check; a 5bda6ba run resumed on cd29301 continues), so runs in progress continue on it.
set -u
# nice applies within a session's autogroup only: lower the whole study's group too
echo 19 > /proc/self/autogroup 2>/dev/null || true
cd /work/frozen/${COMMIT:-cd29301}
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST MUJOCO_GL=egl OMP_NUM_THREADS=1
PY="nice -n 19 /work/main/.venv/bin/python -m mopac_study tasks"
OUT=/work/study4/runs
SETS="--eval-episodes 10 --set rollout_start_states=2000 --set updates_per_step=10 --set mbpo:rollout_start_states=100000"
OFF="--arm mpr_off=mopac,mpr.enabled=False"
HOPPER="--tasks Hopper-v5 --steps 20000 --eval-episodes 10 --out /work/study4/hopper --jobs 1"
# From 2026-12-24 10:15 UTC the Hopper stages run from frozen 763c504, which trains
# bit-identically to cd29301 (750 valve steps of MoPAC from both: every progress.csv value but
# wall time, 271 of 272 checkpoint entries, all but the wall clock) and keeps each run's checkpoint
# every 5,000 steps (`--snapshot-every`), so what MPR stores on Hopper can be looked at mid-training
HOPPER_AT=/work/frozen/763c504
hopper_stage() { (cd "$HOPPER_AT" && stage "$@" --snapshot-every 5000); }
stage() { echo "== $(date -u +%FT%TZ) $*"; $PY "$@" || echo "!! stage failed: $*"; }
ONE="$SETS --out $OUT --jobs 1"  # the hand runs, one at a time per lane
# From 2026-12-24 05:30 UTC (a new machine again; mbpo_r08's and MoPAC's gaiting seeds in progress
# were lost with the old one): both lanes train gaiting first, the arms the issue requires (every
# arm, 3 seeds, 10,000 steps; ~50 min a run), and the Hopper runs (2-3.1 h, lost when a session
# ends inside one) come after. Done and left out of the lanes: valve MoPAC / MPR-off 5 seeds, valve
# baselines 3 seeds, knob MoPAC / MPR-off 3 seeds, valve bf16 seed 0, Hopper MoPAC, MPR-off and
# MBPO seed 0-1 / 0-1 / 0.
# Seven gaiting baselines against four MoPAC / MPR-off runs: lane A trains mbpo_r08's seed 0, then
# MBPO and SAC; lane B its seeds 1-2 after MoPAC and MPR-off. From 2026-12-24 06:24 UTC lane A
# runs the bf16 arm's seeds 1-2 (the 3 seeds) right after gaiting, before the knob's and
# the valve baselines' seeds 3-4 (beyond the issue's 3); the machine of 05:51 (AMD EPYC family 26
# model 2, AVX512-BF16) runs bfloat16 natively, a paper-sized MPR 11.4 s against 29.0 s in float32.
# From 2026-12-24 12:05 UTC (the machine of 05:51 kept; its runs stopped with the last session):
# first the two runs in progress (knob MoPAC seed 3, gaiting's mean model seed 2). Then lane A
# asks whether sigma is also what decides the valve, where MPR helps: sigma 0.2 removed MPR's harm
# on gaiting; if it removes MPR's gain on the valve, the noise explores where the valve needs it
# (~16 min a run here). Then the valve's mean model (gaiting's other second-ablation arm). Lane B
# runs Hopper's sigma 0.2 at seeds 0-1, paired with MoPAC's and MPR-off's seeds 0-1.
# Done and left out: every valve, gaiting and knob arm the issue asks for (3-5 seeds), valve bf16
# and gaiting sigma 0.2 at 3 seeds, gaiting's mean model seeds 0-1, Hopper MoPAC / MPR-off seeds
# 0-1 and MBPO seed 0.
GAIT="--tasks gaiting --steps 10000 $ONE"
VALVE="--tasks valve --steps 5000 $ONE"
first_a() { stage --tasks knob --algos mopac --seeds 4 --steps 5000 $ONE; }
first_b() { stage $GAIT --algos "" --arm mpr_mean=mopac,mpr.mean_model=True --seeds 3; }
# From 2026-12-24 12:35 UTC the arm `mpr_unclipped` (`mpr.mean_before_clip`, new in 7da484b):
# MoPAC's D_model holds no action coordinate within 0.05 of a bound on either hand task, where
# the real data holds 11-23 % (critic's `at_bound`), because Alg. 2 as read here averages actions
# each clipped to the bounds; the arm stores the weighted mean of the unclipped noisy actions,
# clipped once. 7da484b trains bit-identically to cd29301 at every other setting (750 valve steps
# of MoPAC); its stages run from frozen d6ca054, whose mopac_core and mopac_ros are 7da484b's
# (`git diff` empty) and whose study tool takes --seeds A:B, so the two lanes share gaiting's
# three seeds: from 13:00 lane B pauses Hopper's sigma 0.2 (it resumes from its checkpoint after
# them) for seeds 0 and 2, lane A takes seed 1 after the valve's sigma 0.2; then the valve's
# mpr_unclipped, seeds 0-1 in lane A, seed 2 in lane B.
SPLIT_AT=/work/frozen/d6ca054  # its study tool takes --seeds A:B
split_stage() { (cd "$SPLIT_AT" && stage "$@"); }
# From 2026-12-24 15:20 UTC the arm `mpr_opt` (`mpr.mean_model=True` with `mpr.temperature=0.01`)
# on both hand tasks, 3 seeds each: the one setting of Alg. 2 under which a_MPR beat the policy's
# own samples in the model on all four final checkpoints swept (`bench/mpr_sweep.py`, study.md,
# "What MPR stores on gaiting"), so it asks whether MPR that optimises helps gaiting, where the
# paper's MPR hurts, and the valve. From frozen d6ca054 (trains as cd29301 does at the other
# settings), ahead of Hopper's second ablation: a gaiting run is ~30 min of a core, a Hopper run
# 2-2.5 h, and gaiting is where MPR's effect is measurable. Lane A: gaiting seeds 0-1, then the
# valve's; lane B, after Hopper's sigma 0.2 seed 0 (763c504's tool takes no --seeds A:B, so its
# seed 1 is the later stage), seed 2 of each.
# Done and left out since 12:05: the valve's sigma 0.2 and mpr_unclipped, gaiting's mpr_unclipped.
# Then two arms on the valve, the task MPR helps, 3 seeds each: `mpr_feedback` (`mpr.feedback`: the
# weighted deviations replayed around the policy at the replay's own states, closed loop, where
# Alg. 2 replays a_MPR open loop) and `mpr_k1` (`mpr.num_samples=1`: one noisy sample, its actions
# replayed open loop, no weighted mean). In the real task (bench/mpr_sweep.py --real --start
# visited, 2026-12-24 15:21) the paper's a_MPR earns less than the policy's own samples on both hand
# tasks, so what MPR gives the valve is not better sequences; these arms ask whether it is the
# open-loop replay (actions away from the policy's at the states they are stored with) or the
# noise without the averaging.
# Then the valve's MoPAC and MPR-off seeds 5-7: the study's one measured gain of MPR (+1.91 rad,
# 95 % interval [0.01, 3.81] over 5 seeds) rests on an interval that barely excludes zero.
# From 2026-12-24 18:20 UTC `mpr_feedback` on gaiting too (3 seeds, lane A seed 0 after the valve's
# mpr_k1 seed 0, lane B seeds 1-2 after mpr_k1's), ahead of the valve's seeds 5-7 (lane A, all
# three now): with the replay closed loop the valve ended at MPR-off's level (seeds 0-1), so if
# gaiting's also ends at MPR-off's the open-loop replay is what helps the valve and hurts gaiting.
# From the next start on, the valve's `mpr_k1_feedback` (one noisy sample, replayed closed loop:
# mu(s_t) plus the sample's deviation from its own mean action), 3 seeds, after the valve's seeds
# 5-7 and before Hopper: against `mpr_k1` it changes the loop alone at equal noise, against
# MPR-off it adds the sigma 0.5 noise alone (both closed loop), so whether the valve's gain is the
# open loop or the wider actions it stores (`action_offset`) can be told apart. Withdrawn at 19:30
# before it ran: `mpr_k1` (open loop, one sample) ended at MPR-off's level too (8.77 against 8.31 on
# the same seeds), so neither half of the open-loop mean keeps the gain, and the valve's seeds 5-7
# come first: whether the gain stands at 8 seeds decides whether its cause is worth more runs.
# From 2026-12-24 21:30 UTC `mpr_k1` on gaiting (3 seeds: lane B seeds 0-1, pausing Hopper's sigma
# 0.2 seed 1 at its 6,000-step checkpoint, lane A seed 2 after the valve's seed 7), ahead of the
# Hopper ablation: gaiting is the one task where MPR's effect is measured (-1.03 [-1.67, -0.39]),
# and K is the one factor of the list (temperature, K, sigma, horizon) not yet run there.
# Against MoPAC it removes the weighted mean of K samples alone (one sample's actions replayed
# open loop); against MPR-off it adds the sigma 0.5 noise and the open loop.
# From 2026-12-24 21:40 UTC the third Hopper seed of MoPAC (lane A) and MPR-off (lane B) comes
# before the one-seed Hopper arms: the two lines' seeds spread from ~400 to ~2,200 on the final
# policies, so the paper-settings comparison (2 seeds, -899 [-9,926, 8,129]) needs seeds more than
# the ablation needs one run per setting, which that spread would not resolve.
# From 2026-12-24 21:55 UTC the horizon, the one factor of the second-ablation list
# (temperature, K, sigma, horizon) not yet run on any task: gaiting's MoPAC and MPR-off at a fixed
# horizon of 1 (`rollout_horizon=(1,1,1,1)`, the preset's (0,10,2,5) otherwise), 3 seeds each
# (lane A MoPAC, lane B MPR-off), after gaiting's mpr_k1 and before Hopper. At horizon 1 a_MPR is
# the weighted mean of K clipped noisy first actions, one step, nothing replayed open loop: if
# MoPAC is then level with MPR-off, MPR's harm on gaiting comes with its multi-step sequences; if
# it stays behind, from the per-step averaging. The pair has a folder of its own
# (/work/study4/horizon1: a setting every run of a folder's summary shares), so its summary
# compares MoPAC with MPR-off at that horizon.
h1_stage() { split_stage --tasks gaiting --steps 10000 $SETS --set "rollout_horizon=(1,1,1,1)" \
  --out /work/study4/horizon1 --jobs 1 "$@"; }
# From 2026-12-24 22:45 UTC gaiting's `mpr_release` (`mpr.release_replay`: the authors' release's
# sequence, sample 0's noisy actions plus the weighted mean of the noise, clipped at +-1.4), 3
# seeds after the horizon-1 pair (lane A seeds 0-1, lane B seed 2), before Hopper: gaiting's
# mpr_k1 (one sample, no mean) ended level with MPR-off and ahead of MoPAC, so the weighted mean of
# the K executed actions (Alg. 2 as read here) is what hurts gaiting; at lambda 1's near-uniform
# weights the release's sequence is about one noisy sample too, so this asks whether MoPAC as the
# authors ran it is free of that harm.
# From 2026-12-25 00:32 UTC, after the release arm: gaiting's seeds 3-4 of MoPAC, mpr_k1 and
# MPR-off (the paired interval of mpr_k1 against MoPAC, [-0.40, 2.60] with 2 degrees of freedom,
# does not yet exclude zero where the Welch one does), and the temperature alone on gaiting,
# `mpr_t01` (`mpr.temperature=0.1`, 3 seeds): on the hand tasks the temperature was changed only
# together with the mean model (`mpr_opt`); at lambda 1 the weights are near-uniform (largest
# 0.02-0.03), so a smaller lambda concentrates them on fewer samples, a weighted mean nearer one
# sample. If the mean over K is what harms gaiting, mpr_t01 ends between MoPAC and mpr_k1. Lane A
# mpr_t01 seeds 0-1 then the seed-4 runs, lane B mpr_k1 and MoPAC seed 3, mpr_t01 seed 2, MPR-off
# seed 3; the Hopper runs after them.
split_arm() { local arm=$1; shift; split_stage "$@" --algos "" --arm "$arm"; }
OPT=mpr_opt=mopac,mpr.mean_model=True,mpr.temperature=0.01
FEEDBACK=mpr_feedback=mopac,mpr.feedback=True
K1=mpr_k1=mopac,mpr.num_samples=1
RELEASE=mpr_release=mopac,mpr.release_replay=True
T01=mpr_t01=mopac,mpr.temperature=0.1
lane_a() {
  stage $VALVE --algos "" --arm mpr_mean=mopac,mpr.mean_model=True --seeds 3
  split_arm $OPT $GAIT --seeds 0:2
  split_arm $OPT $VALVE --seeds 0:2
  split_arm $FEEDBACK $VALVE --seeds 0:2
  split_arm $K1 $VALVE --seeds 0:1
  split_arm $FEEDBACK $GAIT --seeds 0:1
  split_stage $VALVE --algos mopac $OFF --seeds 5:7
  split_stage $VALVE --algos mopac $OFF --seeds 7:8
  split_arm $K1 $GAIT --seeds 2:3
  h1_stage --algos mopac --seeds 0:3
  split_arm $RELEASE $GAIT --seeds 0:2
  split_arm $T01 $GAIT --seeds 0:2
  split_arm $K1 $GAIT --seeds 4:5
  split_stage $GAIT --algos mopac --seeds 4:5
  hopper_stage $HOPPER --algos mopac --seeds 3
  hopper_stage $HOPPER --algos "" --arm $T01 --seeds 1
  hopper_stage $HOPPER --algos "" --arm $RELEASE --seeds 1
  stage --tasks knob --algos mopac $OFF --seeds 5 --steps 5000 $ONE  # 3 seeds could not tell
  stage $VALVE --algos mopac,mbpo,sac $OFF --arm mbpo_r08=mbpo,real_ratio=0.8 --seeds 5
}
lane_b() {
  split_arm $K1 $GAIT --seeds 0:2
  h1_stage --algos "" $OFF --seeds 0:3
  split_arm $RELEASE $GAIT --seeds 2:3
  split_arm $K1 $GAIT --seeds 3:4
  split_stage $GAIT --algos mopac --seeds 3:4
  split_arm $T01 $GAIT --seeds 2:3
  split_stage $GAIT --algos "" $OFF --seeds 3:5  # seed 4 here, not in lane A: gaiting done sooner
  hopper_stage $HOPPER --algos "" --arm mpr_s02=mopac,mpr.noise_std=0.2 --seeds 1
  split_arm $OPT $GAIT --seeds 2:3
  split_arm $OPT $VALVE --seeds 2:3
  split_arm $FEEDBACK $VALVE --seeds 2:3
  split_arm $K1 $VALVE --seeds 1:3
  split_arm $FEEDBACK $GAIT --seeds 1:3
  hopper_stage $HOPPER --algos "" $OFF --seeds 3  # the third seed of the pair first
  hopper_stage $HOPPER --algos "" --arm mpr_s02=mopac,mpr.noise_std=0.2 --seeds 2
  hopper_stage $HOPPER --algos "" --arm mpr_k20=mopac,mpr.num_samples=20 --seeds 1
  hopper_stage $HOPPER --algos mbpo --seeds 2
}
# STEPS="lanes" ./run.sh skips the first step; LANES="b" restarts one lane alone
for step in ${STEPS:-first lanes}; do
  case $step in
    first) first_a & first_b & wait ;;
    lanes) for lane in ${LANES:-a b}; do "lane_$lane" & done; wait ;;
  esac
done
echo "== $(date -u +%FT%TZ) queue done"
