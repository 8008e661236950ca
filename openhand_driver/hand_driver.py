"""The hand driver node: the Model Q's four servos on a Dynamixel bus as ROS topics.

Publishes /hand/joint_states (sensor QoS, every cycle, the joints whose servos answered; none
when no servo did), the latched /hand/torque_enabled (on start and on every change: e-stop,
/hand/enable, the command watchdog's torque_off) and /diagnostics; takes /hand/command (position
goals by joint name), /hand/enable (SetBool), /hand/reboot (Trigger) and the latched /estop.
Releasing the e-stop leaves torque off until /hand/enable. Torque goes off on shutdown, SIGINT
and SIGTERM. The sim node serves the same interface through the same `HandNode`.

    python -m openhand_driver.hand_driver --ros-args -p port:=emulated
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import SetBool, Trigger

from openhand_driver.bus_params import declare_motor, open_bus
from openhand_driver.hand_controller import HandConfig, HandController, HandState, ServoBus
from openhand_driver.motors import Motor, default_hand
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


class HandNode(SafeNode):
    """The ROS side of a `HandController`, shared by the hand driver and the sim node: takes
    /hand/command, /hand/enable, /hand/reboot and the latched /estop, publishes /hand/joint_states
    (`publish_joint_states`) and the latched /hand/torque_enabled. Declares the parameters of
    `config` (`HandConfig` or a subclass with other defaults). A subclass calls `start_hand`
    with its bus, then `cycle` (with `lock` held: the callbacks take it, whatever thread they run
    on) at its control rate; `now` is the controller's clock (s). `command` and `estop` run with
    `lock` held, for a subclass to extend.
    """

    def __init__(self, name: str, config: type[HandConfig] = HandConfig) -> None:
        super().__init__(name)
        self.hand_config = declare_config(self, config)
        self.lock = threading.Lock()

    def now(self) -> float:
        return time.monotonic()

    def start_hand(self, bus: ServoBus, motors: list[Motor], enable: bool) -> None:
        """Set the servos up, wire the topics and services, and switch torque on if `enable`
        (last: nothing after it can fail and leave torque on unattended)."""
        self.hand = HandController(bus, motors, self.hand_config, log=self.get_logger().warning)
        for fault in self.hand.setup():
            self.get_logger().error(f"set-up: {fault}")
        self.joint_pub = self.create_publisher(JointState, topics.HAND_JOINT_STATES,
                                               topics.SENSOR_QOS)
        self.torque_state = TorqueStatePublisher(self)
        self.create_subscription(JointState, topics.HAND_COMMAND, self.on_command,
                                 topics.COMMAND_QOS)
        self.create_subscription(Bool, topics.ESTOP, self.on_estop, topics.LATCHED_QOS)
        self.create_service(SetBool, topics.HAND_ENABLE, self.on_enable)
        self.create_service(Trigger, topics.HAND_REBOOT, self.on_reboot)
        if enable:
            self.get_logger().info(self.hand.enable(True, self.now())[1])
        self.torque_state.update(self.hand.enabled)

    def cycle(self) -> HandState:
        """One controller cycle (with `lock` held); the watchdog may switch torque off."""
        state = self.hand.cycle(self.now())
        self.torque_state.update(self.hand.enabled)
        return state

    def publish_joint_states(self, state: HandState, stamp: Time) -> None:
        """The joints that answered; nothing when none did, so consumers see the states stop."""
        if state.names:
            msg = JointState(name=state.names, position=state.position, velocity=state.velocity,
                             effort=state.effort)
            msg.header.stamp = stamp
            self.joint_pub.publish(msg)

    def command(self, names: list[str], positions: list[float]) -> tuple[bool, str]:
        return self.hand.command(names, positions, self.now())

    def estop(self, active: bool) -> None:
        self.hand.estop(active)

    def on_command(self, msg: JointState) -> None:
        with self.lock:
            accepted, note = self.command(list(msg.name), list(msg.position))
        if not accepted:
            self.get_logger().error(note)
        elif note:
            self.get_logger().warning(note, throttle_duration_sec=1.0)

    def on_estop(self, msg: Bool) -> None:
        with self.lock:
            self.estop(msg.data)
            self.torque_state.update(self.hand.enabled)
        self.get_logger().warning("e-stop: torque off" if msg.data else
                                  "e-stop released: torque stays off until /hand/enable")

    def on_enable(self, request: SetBool.Request, response: SetBool.Response
                  ) -> SetBool.Response:
        with self.lock:
            response.success, response.message = self.hand.enable(request.data, self.now())
            self.torque_state.update(self.hand.enabled)  # published before the reply
        note = f"enable {request.data}: {response.message}"
        if response.success:
            self.get_logger().info(note)
        else:
            self.get_logger().error(note)
        return response

    def on_reboot(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        with self.lock:
            response.success, response.message = self.hand.reboot(self.now())
        self.get_logger().info(f"reboot: {response.message}")
        return response


class HandDriverNode(HandNode):
    """The hand driver: `HandNode` over a Dynamixel bus, cycled by a timer."""

    def __init__(self) -> None:
        super().__init__("hand_driver")
        motors = [declare_motor(self, m) for m in default_hand()]
        node_cfg = declare_config(self, HandDriverConfig)
        self.bus, self.emulator = open_bus(self, [m.servo_id for m in motors])
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                              topics.EVENT_QOS)
        self.create_timer(1.0 / node_cfg.rate, self.on_cycle)
        self.create_timer(node_cfg.diagnostics_period, self.on_diagnostics)
        self.start_hand(self.bus, motors, node_cfg.enable_on_start)
        self.get_logger().info(f"hand driver on {self.bus.port_name} at {node_cfg.rate:.0f} Hz")

    def on_cycle(self) -> None:
        with self.lock:
            # stamped when the positions are asked for: the answers, the goal writes and the
            # health polls of the cycle come after
            stamp = self.get_clock().now().to_msg()
            state = self.cycle()
        self.publish_joint_states(state, stamp)

    def on_diagnostics(self) -> None:
        with self.lock:
            reports = self.hand.report()
        self.diag_pub.publish(diagnostics(self, reports))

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
