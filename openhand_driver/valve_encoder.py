"""The valve encoder node: a torque-disabled Dynamixel read as a multi-turn valve angle.

Publishes /valve/joint_states (name `valve`, unwrapped angle in rad, velocity in rad/s; sensor
QoS) and /diagnostics; offers /valve/home (Trigger: engage torque, drive to `home_angle`,
disengage) when `home_service` is true.

    python -m openhand_driver.valve_encoder --ros-args -p port:=/dev/ttyUSB1 -p valve.id:=1
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from openhand_driver.bus_params import declare_motor, open_bus
from openhand_driver.valve import DEFAULT_VALVE, ValveConfig, ValveEncoder
from ros_support import topics
from ros_support.node import SafeNode, declare_config, diagnostics, run


@dataclass
class ValveEncoderNodeConfig:
    """The valve encoder node's own parameters (besides ValveConfig, the motor and the bus)."""

    rate: float = 50.0
    """Hz, reads and /valve/joint_states messages"""
    home_service: bool = True
    """offer /valve/home"""


class ValveEncoderNode(SafeNode):
    """Thin ROS shell around `ValveEncoder`; homing waits in its own callback group."""

    def __init__(self) -> None:
        super().__init__("valve_encoder")
        motor = declare_motor(self, DEFAULT_VALVE)
        config = declare_config(self, ValveConfig)
        node_cfg = declare_config(self, ValveEncoderNodeConfig)
        self.bus, self.emulator = open_bus(self, [motor.servo_id])
        self.valve = ValveEncoder(self.bus, motor, config, log=self.get_logger().warning)
        fault = self.valve.setup()
        if fault:
            self.get_logger().error(f"set-up: {fault}")
        self.joint_pub = self.create_publisher(JointState, topics.VALVE_JOINT_STATES,
                                               topics.SENSOR_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                              topics.EVENT_QOS)
        self.create_timer(1.0 / node_cfg.rate, self.on_cycle)
        self.create_timer(1.0, self.on_diagnostics)
        if node_cfg.home_service:
            self.create_service(Trigger, topics.VALVE_HOME, self.on_home,
                                callback_group=MutuallyExclusiveCallbackGroup())
        self.get_logger().info(f"valve encoder on {self.bus.port_name}, id {motor.servo_id}, "
                               f"{node_cfg.rate:.0f} Hz")

    def on_cycle(self) -> None:
        stamp = self.get_clock().now().to_msg()  # when the angle is asked for, not answered
        reading = self.valve.read(time.monotonic())
        if reading is None:
            return
        msg = JointState()
        msg.header.stamp = stamp
        msg.name, msg.position, msg.velocity = ["valve"], [reading.angle], [reading.velocity]
        self.joint_pub.publish(msg)

    def on_home(self, request: Trigger.Request, response: Trigger.Response
                ) -> Trigger.Response:
        started, message = self.valve.request_home(time.monotonic())
        if started and not self.valve.home_done.wait(self.valve.config.home_timeout + 5.0):
            self.valve.release()
            started, message = False, "homing got no readings"
        elif started:
            started, message = self.valve.home_result
        response.success, response.message = started, message
        self.get_logger().info(f"home: {message}")
        return response

    def on_diagnostics(self) -> None:
        self.diag_pub.publish(diagnostics(self, [self.valve.report()]))

    def make_safe(self) -> None:
        if self.bus.is_open:
            self.valve.release()
            self.bus.close()
        if self.emulator is not None:
            self.emulator.close()


def main(args: list[str] | None = None) -> None:
    run("valve_encoder", ValveEncoderNode, args, threads=2)


if __name__ == "__main__":
    main()
