# Profile `offline`: train an agent from a recorded run, no ROS graph, no hardware:
#   python -m bringup offline --run-dir runs/sim-20260101-120000
# reads the run's MCAP log (/mopac/transition) and writes the checkpoint to RUN_DIR/offline,
# where a learner node can warm-start from it. Keys: docs/bringup.md.
profile: offline
run_dir: runs/sim              # the recorded run; give yours with --run-dir
exit_when: {node: offline, exits: true}

nodes:
  - name: offline
    module: mopac_ros.offline
    ros: false                 # a plain job: no --ros-args, no params file
    role: learning
    stop_timeout: 30.0         # s to save on Ctrl-C
    args: [train, "${run_dir}", --algo, mopac, --out, "${run_dir}/offline"]
