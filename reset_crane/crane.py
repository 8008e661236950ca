"""The reset crane node: `/crane/reset` lifts the dropped object into the palm, holds it and
lowers it to its start pose, over a Dynamixel winch (real bus or `port:=emulated`).

Offers /crane/reset (std_srvs/Trigger, returns when the reset is done or failed, with the
reason); publishes /crane/state (std_msgs/String: idle, lifting, holding, lowering, releasing,
fault; latched) on every transition and /diagnostics; takes the latched /estop. Torque off on
shutdown.

    python -m reset_crane.crane --ros-args -p port:=/dev/ttyUSB2 -p winch.servo_id:=20
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.callback_groups import ReentrantCallbackGroup
from std_msgs.msg import Bool, String
from std_srvs.srv import Trigger

from openhand_driver.bus_params import open_bus
from reset_crane.sequence import CraneConfig, Phase, ResetSequence
from reset_crane.winch import DynamixelWinch, WinchConfig
from ros_support import topics
from ros_support.node import SafeNode, declare_config, diagnostics, run
from ros_support.report import ERROR, OK, WARN, StatusReport


@dataclass
class CraneNodeConfig:
    """The crane node's own parameters (besides CraneConfig, WinchConfig and the bus)."""

    rate: float = 50.0
    """Hz, steps of the reset sequence"""


class CraneNode(SafeNode):
    """Thin ROS shell around `ResetSequence`; the service waits while the timer steps."""

    def __init__(self) -> None:
        super().__init__("reset_crane")
        winch_config = declare_config(self, WinchConfig, "winch.")
        self.config = declare_config(self, CraneConfig)
        node_cfg = declare_config(self, CraneNodeConfig)
        self.bus, self.emulator = open_bus(self, [winch_config.servo_id])
        self.winch = DynamixelWinch(self.bus, winch_config)
        fault = self.winch.setup()
        if fault:
            self.get_logger().error(f"winch set-up: {fault}")
        self.sequence = ResetSequence(self.winch, self.config, log=self.get_logger().info)
        self.estopped = False
        self._lock = threading.Lock()
        self._finished = threading.Event()
        self._published = len(self.sequence.transitions)
        self.state_pub = self.create_publisher(String, topics.CRANE_STATE,
                                               topics.LATCHED_HISTORY_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                              topics.EVENT_QOS)
        self.create_subscription(Bool, topics.ESTOP, self.on_estop, topics.LATCHED_QOS)
        self.create_service(Trigger, topics.CRANE_RESET, self.on_reset,
                            callback_group=ReentrantCallbackGroup())
        self.create_timer(1.0 / node_cfg.rate, self.on_step)
        self.create_timer(1.0, self.on_diagnostics)
        self.state_pub.publish(String(data=self.sequence.phase.value))
        self.get_logger().info(f"reset crane on {self.bus.port_name}, "
                               f"winch id {winch_config.servo_id}")

    def _longest_reset(self) -> float:
        c = self.config
        return c.lift_timeout + c.hold_time + c.lower_timeout + c.release_timeout + 5.0

    def on_reset(self, request: Trigger.Request, response: Trigger.Response
                 ) -> Trigger.Response:
        with self._lock:
            if self.estopped:
                response.success, response.message = False, "reset refused: e-stop active"
                return response
            started, message = self.sequence.start(time.monotonic())
            if started:
                self._finished.clear()
            self._publish_transitions()
        if started and not self._finished.wait(self._longest_reset()):
            with self._lock:
                self.sequence.abort("no progress (the control timer stopped)", time.monotonic())
        response.success, response.message = self.sequence.result if started else (False,
                                                                                    message)
        self.get_logger().info(f"reset: {response.message}")
        return response

    def on_step(self) -> None:
        with self._lock:
            was_running = self.sequence.running
            self.sequence.step(time.monotonic())
            self._publish_transitions()
            if was_running and not self.sequence.running:
                self._finished.set()

    def on_estop(self, msg: Bool) -> None:
        with self._lock:
            self.estopped = msg.data
            if msg.data:
                was_running = self.sequence.running
                self.sequence.abort("e-stop", time.monotonic())
                self._publish_transitions()
                if was_running:
                    self._finished.set()
        self.get_logger().warning("e-stop: winch released" if msg.data else "e-stop released")

    def _publish_transitions(self) -> None:
        for transition in self.sequence.transitions[self._published:]:
            self.state_pub.publish(String(data=transition.target.value))
        self._published = len(self.sequence.transitions)

    def on_diagnostics(self) -> None:
        with self._lock:
            winch = self.winch.read()
        phase = self.sequence.phase
        level = ERROR if phase is Phase.FAULT else WARN if self.estopped or winch.fault else OK
        message = (self.sequence.result[1] if phase is Phase.FAULT
                   else f"{phase.value}, winch: {winch.fault}" if winch.fault else phase.value)
        last = self.sequence.transitions[-1].reason if self.sequence.transitions else ""
        report = StatusReport("reset_crane", level, message, self.bus.port_name,
                              {"phase": phase.value, "estop": str(self.estopped),
                               "last_transition": last, "wound_m": f"{winch.wound:.4f}",
                               "current_A": f"{winch.current:.3f}"})
        self.diag_pub.publish(diagnostics(self, [report]))

    def make_safe(self) -> None:
        if self.bus.is_open:
            self.winch.release()
            self.bus.close()
        if self.emulator is not None:
            self.emulator.close()


def main(args: list[str] | None = None) -> None:
    run("reset_crane", CraneNode, args, threads=3)


if __name__ == "__main__":
    main()
