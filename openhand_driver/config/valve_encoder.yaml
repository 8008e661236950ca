# Default parameters of the valve encoder (python -m openhand_driver.valve_encoder --ros-args
# --params-file openhand_driver/config/valve_encoder.yaml). The valve servo needs its own bus.
valve_encoder:
  ros__parameters:
    port: /dev/ttyUSB1        # or a pty path, or "emulated"
    baud: 1000000
    latency_timer: 16.0       # ms; 1.0 once the udev rule of docs/hardware.md sets it
    retries: 2
    rate: 50.0
    home_service: true
    home_angle: 0.0
    home_timeout: 5.0
    home_tolerance: 0.03
    home_current_limit: 0.5
    valve: {id: 1, direction: 1, zero_offset: 0, lower: -.inf, upper: .inf}
