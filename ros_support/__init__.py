"""ros_support: the bottom layer of the graph's packages, imported by all of them.

`params` and `report` are ROS-free (config-dataclass fields with ranges, plain health reports);
`node` (parameters, diagnostics, service calls, the run loop), `executor` and `topics` (every
topic and service name with its QoS) use rclpy.
"""
