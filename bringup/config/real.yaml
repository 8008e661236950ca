# Profile `real`: learn on the physical Model Q hand (python -m bringup real).
# Before the first run: docs/hardware.md (ports, IDs, calibration) and docs/calibration.md
# (camera). Ends when the learner has done its `epochs`, or on Ctrl-C (ordered shutdown: the env
# stops commanding first, then the hand driver and crane torque off). Keys: docs/bringup.md.
profile: real
ros_domain_id: null
discovery_range: LOCALHOST     # SUBNET to run the learner on another host of the lab network
use_sim_time: false
run_dir: runs/real-${stamp}
shutdown_timeout: 10.0
exit_when: {node: learner, exits: true}

nodes:
  - name: hand_driver
    module: openhand_driver.hand_driver
    role: actuator
    parameters:
      port: /dev/openhand      # udev name of the hand's U2D2 (docs/hardware.md); or `emulated`
  - name: valve_encoder
    module: openhand_driver.valve_encoder
    role: sensor
    parameters:
      port: /dev/valve         # the valve's own bus
  - name: tracker
    module: apriltag_tracker.tracker
    role: sensor
    critical: false            # valve rotation does not need the object pose
    parameters:
      source: "0"              # camera device index or path
      calibration_file: config/camera.yaml   # docs/calibration.md
      tag_size: 0.04           # m, edge of the printed tag's black square
  - name: crane
    module: reset_crane.crane
    role: actuator
    parameters:
      port: /dev/crane         # the winch's bus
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
      epochs: 10
  - name: env
    module: mopac_ros.env
    role: controller
    parameters:
      scene: valve
