# Profile `sim`: learn valve rotation against the MuJoCo sim node (python -m bringup sim).
# The main job: ends by itself when the learner has done its `epochs` and exits; leaves the run
# folder (MCAP log, checkpoints, learning-curve plot). Keys: docs/bringup.md.
profile: sim
ros_domain_id: null            # null: the environment's ROS_DOMAIN_ID
discovery_range: LOCALHOST     # the whole graph on this host
use_sim_time: true             # every node runs on the sim's /clock (except the sim itself)
run_dir: runs/sim-${stamp}     # --run-dir DIR to resume a run
shutdown_timeout: 10.0         # s per shutdown stage before SIGTERM, again before SIGKILL
exit_when: {node: learner, exits: true}

# Start order: the sim and the tracker first, the recorder before the loop's nodes so it logs
# from the first step, the env last (it starts the control loop).
nodes:
  - name: sim
    module: mopac_ros.sim
    role: actuator             # stands in for the hand driver, valve encoder and crane
    parameters:
      use_sim_time: false      # the sim publishes /clock
      scene: valve
      real_time_factor: 3.0    # sim s per wall s
      joint_state_rate: 50.0   # Hz (sim time): the contract's minimum; at 3x real time that is
                               # still 150 messages/s per topic for the env node to take in
      render: true             # camera images for the tracker
      camera_rate: 10.0        # Hz (sim time)
      image_width: 320
      image_height: 240
  - name: tracker
    module: apriltag_tracker.tracker
    role: sensor
    critical: false            # valve rotation does not need the object pose
    parameters:
      source: ""               # subscribe to the sim's /camera/image_raw + camera_info
      tag_size: 0.0288         # m, the sim's TAG_SIZE (mopac_ros/sim/hand_model/model.py)
      publish_annotated: false
  - name: recorder
    module: mopac_ros.recorder
    role: recorder
    parameters:
      run_dir: ${run_dir}/mcap_${stamp}   # a new rosbag2 folder per start (resumed runs too)
  - name: learner
    module: mopac_ros.learner
    role: learning
    stop_timeout: 30.0         # s to save its checkpoint and replay buffers on SIGINT
    parameters:
      run_dir: ${run_dir}      # checkpoint, progress.csv, learning_curve.png
      task: OpenHandValve-v0
      algo: mopac
      epochs: 12
      # Short-budget robot settings (the paper's 50-step episodes, 5 per epoch, MPR horizon
      # 2 -> 5) with 10 instead of 20 gradient steps per env step and 2,000 instead of 10,000
      # MPR start states: learning takes off at epochs ~7-8, ~2-3 min per epoch on 2 cores.
      overrides: [updates_per_step=10, rollout_start_states=2000]
      train_when_idle: 2.0       # s without data: train while the env holds at epoch ends (the
                                 # paper's protocol); longer than any gap within an epoch
  - name: env
    module: mopac_ros.env
    role: controller
    parameters:
      scene: valve
      transition_subscribers: 2   # the learner and the recorder
      action_timeout: 0.15        # s (sim): 50 ms of wall time at the default 3x real time
      eval_episodes: 2            # deterministic episodes after each epoch's 5 training ones
      sensor_timeout: 1.5         # s (sim): 0.5 s of wall time at 3x real time
