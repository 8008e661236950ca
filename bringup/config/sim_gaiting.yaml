# Profile `sim_gaiting`: learn finger gaiting against the MuJoCo sim node with the AprilTag
# tracker in the loop (python -m bringup --config bringup/config/sim_gaiting.yaml). The sim
# renders its camera; the tracker turns the frames into /object/pose (the apple's pose in the
# palm frame) and /object/visible; the env node builds the gaiting observation and reward from
# them and calls /crane/reset (the sim's tether crane) before every episode. Ends when the
# learner has done its `epochs`. Keys: docs/bringup.md; this profile: its "Finger gaiting" part.
profile: sim_gaiting
ros_domain_id: null            # null: the environment's ROS_DOMAIN_ID
discovery_range: LOCALHOST     # the whole graph on this host
use_sim_time: true             # every node runs on the sim's /clock (except the sim itself)
run_dir: runs/sim_gaiting-${stamp}   # --run-dir DIR to resume a run
shutdown_timeout: 10.0         # s per shutdown stage before SIGTERM, again before SIGKILL
exit_when: {node: learner, exits: true}
env:
  # Whole camera images over shared memory, so best-effort frames are not lost in fragments
  # (docs/calibration.md, "Image transport"): needed from 640x480 (--set sim.image_width=640
  # --set sim.image_height=480), harmless at 320x240; and, as bringup's own fastdds_localhost.xml,
  # UDP on 127.0.0.1 only, the file deciding discovery (SYSTEM_DEFAULT). ${repo}: wherever
  # bringup starts.
  FASTRTPS_DEFAULT_PROFILES_FILE: ${repo}/bringup/config/fastdds_localhost_large_images.xml
  ROS_AUTOMATIC_DISCOVERY_RANGE: SYSTEM_DEFAULT

# Start order: the sim and the tracker first, the recorder before the loop's nodes so it logs
# from the first step, the env last (it starts the control loop).
nodes:
  - name: sim
    module: mopac_ros.sim
    role: actuator             # stands in for the hand driver, camera and crane
    parameters:
      use_sim_time: false      # the sim publishes /clock
      scene: gaiting           # the tagged apple and the tether crane
      real_time_factor: 2.0    # sim s per wall s
      render: true             # camera images for the tracker (not fast mode's ground truth)
      camera_rate: 10.0        # Hz (sim time): two frames per 0.2 s control step
      image_width: 320
      image_height: 240
  - name: tracker
    module: apriltag_tracker.tracker
    role: sensor               # critical (the default): gaiting has no other object pose
    # tracker_sim.yaml first (the sim camera's pose in the palm frame, the apple's tag and its
    # place on the apple, sim-sized detection); the parameters below come after it and win.
    args: [--ros-args, --params-file, "${repo}/apriltag_tracker/config/tracker_sim.yaml", --]
    parameters:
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
      task: OpenHandGaiting-v0
      algo: mopac
      epochs: 8
      overrides: [updates_per_step=10, rollout_start_states=2000]   # as the valve's sim profile
  - name: env
    module: mopac_ros.env
    role: controller
    parameters:
      scene: gaiting
      reset_object: true       # /crane/reset before every episode: the apple back in the grasp
      transition_subscribers: 2   # the learner and the recorder
