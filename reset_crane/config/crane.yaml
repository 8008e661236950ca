# Default parameters of the reset crane (python -m reset_crane.crane --ros-args
# --params-file reset_crane/config/crane.yaml). Lengths: tether wound in from the rest
# position (where the winch is at start-up, tether slack), m; speeds m/s; currents A; times s.
reset_crane:
  ros__parameters:
    port: /dev/ttyUSB2        # or a pty path, or "emulated"
    baud: 1000000
    latency_timer: 16.0       # ms; 1.0 once the udev rule of docs/hardware.md sets it
    retries: 2
    rate: 50.0
    winch:
      servo_id: 20
      spool_radius: 0.015
      direction: 1
      current_limit: 1.2
    palm_wound: 0.15
    palm_window: 0.03
    palm_current: 0.6
    lift_speed: 0.04
    lift_timeout: 8.0
    hold_time: 2.0
    start_wound: 0.05
    lower_speed: 0.02
    lower_timeout: 10.0
    slack_wound: 0.0
    release_speed: 0.05
    release_timeout: 5.0
    slack_current: 0.2
    stall_current: 0.9
    max_lag: 0.02
    tolerance: 0.003
