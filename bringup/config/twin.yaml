# Profile `twin`: the `real` profile on the hardware twin (python -m bringup twin): the same
# nodes with the same parameters, but the Dynamixel ports are the twin's emulated buses and the
# camera is the twin's rendered one. The twin (mopac_ros.sim.twin_node) starts first and steps
# the MuJoCo scene at real time; bringup starts the others once its ports are linked in
# ${run_dir}/twin. tests/bringup/test_configs.py keeps everything else equal to real.yaml.
# Gaiting: --set twin.scene=gaiting --set env.scene=gaiting --set env.reset_object=true
# --set learner.task=OpenHandGaiting-v0. Faults: /twin/fault (docs/simulation.md, "Hardware twin").
profile: twin
ros_domain_id: null
discovery_range: LOCALHOST     # SUBNET to run the learner on another host of the lab network
use_sim_time: false
run_dir: runs/twin-${stamp}
shutdown_timeout: 10.0
exit_when: {node: learner, exits: true}

nodes:
  - name: twin
    module: mopac_ros.sim.twin_node
    role: hardware             # stopped last: the drivers make it safe before it goes
    ready_file: ${run_dir}/twin/ready
    parameters:
      link_dir: ${run_dir}/twin
      scene: valve
  - name: hand_driver
    module: openhand_driver.hand_driver
    role: actuator
    parameters:
      port: ${run_dir}/twin/hand
  - name: valve_encoder
    module: openhand_driver.valve_encoder
    role: sensor
    parameters:
      port: ${run_dir}/twin/valve
  - name: tracker
    module: apriltag_tracker.tracker
    role: sensor
    critical: false            # valve rotation does not need the object pose
    # the camera: the twin's /camera/image_raw + camera_info, with the sim camera's pose in the
    # palm frame and the apple's tag (tracker_sim.yaml; the parameters below win)
    args: [--ros-args, --params-file, "${repo}/apriltag_tracker/config/tracker_sim.yaml", --]
    parameters:
      source: ""
      calibration_file: ""
      tag_size: 0.0288         # m, the twin's tag (mopac_ros/sim/hand_model/model.py TAG_SIZE)
  - name: crane
    module: reset_crane.crane
    role: actuator
    parameters:
      port: ${run_dir}/twin/crane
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
