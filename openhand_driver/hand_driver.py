"""The hand driver node: the Model Q's four servos on a Dynamixel bus as ROS topics.

Publishes /hand/joint_states (sensor QoS, every cycle, the joints whose servos answered; none
when no servo did), the latched /hand/torque_enabled (on start and on every change: e-stop,
/hand/enable, the command watchdog's torque_off) and /diagnostics; takes /hand/command (position
goals by joint name), /hand/enable (SetBool), /hand/reboot (Trigger) and the latched /estop.
Releasing the e-stop leaves torque off until /hand/enable. Torque goes off on shutdown, SIGINT
and SIGTERM.

    python -m openhand_driver.hand_driver --ros-args -p port:=emulated
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import SetBool, Trigger

from openhand_driver.bus_params import declare_motor, open_bus
from openhand_driver.hand_controller import HandConfig, HandController
from openhand_driver.motors import default_hand
from ros_support import topics
from ros_support.node import SafeNode, declare_config, diagnostics, run
from ros_support.params import bounded


@dataclass
class HandDriverConfig:
    """The hand driver node's own parameters (besides HandConfig, the motors and the bus)."""

    rate: float = bounded(100.0, low=50.0)
    """Hz, bus cycles and joint state messages; at least 50 Hz"""
    enable_on_start: bool = True
    """torque on (holding the present pose) once set up"""
    diagnostics_period: float = 0.5
    """s between /diagnostics"""


class TorqueStatePublisher:
    """/hand/torque_enabled of a hand node (the driver, the sim): `update` with the torque state
    on start and after anything that may change it; it publishes only changes."""

    def __init__(self, node: Node) -> None:
        self._pub = node.create_publisher(Bool, topics.HAND_TORQUE_ENABLED, topics.LATCHED_QOS)
        self._published: bool | None = None

    def update(self, enabled: bool) -> None:
        if enabled != self._published:
            self._published = enabled
            self._pub.publish(Bool(data=enabled))


class HandDriverNode(SafeNode):
    """Thin ROS shell around `HandController`."""

    def __init__(self) -> None:
        super().__init__("hand_driver")
        motors = [declare_motor(self, m) for m in default_hand()]
        config = declare_config(self, HandConfig)
        node_cfg = declare_config(self, HandDriverConfig)
        self.bus, self.emulator = open_bus(self, [m.servo_id for m in motors])
        self.hand = HandController(self.bus, motors, config, log=self.get_logger().warning)
        for fault in self.hand.setup():
            self.get_logger().error(f"set-up: {fault}")

        self.joint_pub = self.create_publisher(JointState, topics.HAND_JOINT_STATES,
                                               topics.SENSOR_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                              topics.EVENT_QOS)
        self.torque_state = TorqueStatePublisher(self)
        self.create_subscription(JointState, topics.HAND_COMMAND, self.on_command,
                                 topics.COMMAND_QOS)
        self.create_subscription(Bool, topics.ESTOP, self.on_estop, topics.LATCHED_QOS)
        self.create_service(SetBool, topics.HAND_ENABLE, self.on_enable)
        self.create_service(Trigger, topics.HAND_REBOOT, self.on_reboot)
        self.create_timer(1.0 / node_cfg.rate, self.on_cycle)
        self.create_timer(node_cfg.diagnostics_period, self.on_diagnostics)
        # last: nothing after it can fail and leave torque on unattended
        if node_cfg.enable_on_start:
            self.get_logger().info(self.hand.enable(True, time.monotonic())[1])
        self.torque_state.update(self.hand.enabled)
        self.get_logger().info(f"hand driver on {self.bus.port_name} at {node_cfg.rate:.0f} Hz")

    def on_cycle(self) -> None:
        state = self.hand.cycle(time.monotonic())
        self.torque_state.update(self.hand.enabled)  # the command watchdog may switch it off
        if not state.names:  # no servo answered: silence, so consumers see the states stop
            return
        msg = JointState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.name, msg.position = state.names, state.position
        msg.velocity, msg.effort = state.velocity, state.effort
        self.joint_pub.publish(msg)

    def on_command(self, msg: JointState) -> None:
        accepted, note = self.hand.command(list(msg.name), list(msg.position), time.monotonic())
        if not accepted:
            self.get_logger().error(note)
        elif note:
            self.get_logger().warning(note, throttle_duration_sec=1.0)

    def on_estop(self, msg: Bool) -> None:
        self.hand.estop(msg.data)
        self.torque_state.update(self.hand.enabled)
        self.get_logger().warning("e-stop: torque off" if msg.data else
                                  "e-stop released: torque stays off until /hand/enable")

    def on_enable(self, request: SetBool.Request, response: SetBool.Response
                  ) -> SetBool.Response:
        response.success, response.message = self.hand.enable(request.data, time.monotonic())
        self.torque_state.update(self.hand.enabled)  # published before the reply
        note = f"enable {request.data}: {response.message}"
        if response.success:
            self.get_logger().info(note)
        else:
            self.get_logger().error(note)
        return response

    def on_reboot(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        response.success, response.message = self.hand.reboot(time.monotonic())
        self.get_logger().info(f"reboot: {response.message}")
        return response

    def on_diagnostics(self) -> None:
        self.diag_pub.publish(diagnostics(self, self.hand.report()))

    def make_safe(self) -> None:
        """Torque off every servo (unicast, then broadcast), close the port."""
        if self.bus.is_open:
            self.hand.enable(False, time.monotonic())
            self.bus.estop()
            self.bus.close()
        if self.emulator is not None:
            self.emulator.close()


def main(args: list[str] | None = None) -> None:
    run("hand_driver", HandDriverNode, args)


if __name__ == "__main__":
    main()
