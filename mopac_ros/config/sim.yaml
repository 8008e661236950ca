# Default parameters of the MuJoCo sim node (python -m mopac_ros.sim --ros-args --params-file ...)
sim:
  ros__parameters:
    scene: valve              # valve | knob | gaiting
    real_time_factor: 1.0     # sim s per wall s; 0 = as fast as possible
    joint_state_rate: 100.0   # Hz (sim time): /clock, /hand/joint_states, /valve/joint_states
    camera_rate: 30.0         # Hz (sim time): camera frames, or object poses in fast mode
    render: true              # false = fast mode: /object/pose + /object/visible from ground truth
    image_width: 640
    image_height: 480
    palm_frame: palm
    camera_frame: camera
    crane_timeout: 40.0       # s (wall) a /crane/reset call may take
    seed: 0
    # domain randomisation, drawn once at start (relative spreads; 0 = off)
    randomize_friction: 0.0
    randomize_damping: 0.0
    randomize_valve_friction: 0.0
    randomize_mass: 0.0
    sensor_noise: 0.0         # rad (motor and valve angles; velocities 10x, efforts 0.05x)
