# Default parameters of the hand driver (python -m openhand_driver.hand_driver --ros-args
# --params-file openhand_driver/config/hand_driver.yaml). Angles in rad, currents in A, times in s.
# Joint angle = direction * (counts - zero_offset) * 2*pi / 4096; see docs/hardware.md to calibrate.
hand_driver:
  ros__parameters:
    port: /dev/ttyUSB0        # or a pty path, or "emulated"
    baud: 1000000
    latency_timer: 16.0       # ms; 1.0 once the udev rule of docs/hardware.md sets it
    rate: 100.0               # Hz, >= 50
    enable_on_start: true
    retries: 2
    diagnostics_period: 0.5
    current_limit: 0.92       # 0.4 of stall current; 0..3.209 (the register's 1193 units)
    overload_current: 0.8     # 0..3.209
    overload_time: 0.3
    command_timeout: 1.0
    timeout_action: hold      # or torque_off
    bus_watchdog: 0.5         # 0..2.54 (the register's 127 x 20 ms); 0 = off
    health_period: 1.0
    # The lab's ranges in the sim's convention: 0 = open, positive closes; twist 0 = mid-travel.
    twist:  {id: 13, direction: 1,  zero_offset: 2026, lower: -1.0983, upper: 1.0999}
    pair:   {id: 12, direction: -1, zero_offset: 3685, lower: 0.0,     upper: 3.1401}
    finger: {id: 11, direction: 1,  zero_offset: 204,  lower: 0.0,     upper: 2.8271}
    thumb:  {id: 10, direction: 1,  zero_offset: 204,  lower: 0.0,     upper: 2.8271}
