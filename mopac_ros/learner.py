"""Learner node: answers `/mopac/observation` with `/mopac/action` from the current policy, and
trains (model fit, MPR, SAC: the mopac_core agents) in a background thread on the
`/mopac/transition`s it receives, so acting never waits for training.

    python -m mopac_ros.learner --ros-args -p algo:=mopac -p run_dir:=runs/sim -p epochs:=10

On start it resumes from `run_dir`'s checkpoint if there is one (or warm-starts from
`init_from`, e.g. an offline-trained run). It checkpoints after every logged evaluation, on
`/mopac/save` and on shutdown, publishes `/mopac/learner/status` and `/diagnostics`, and after
`epochs` evaluations (if set) saves, writes `learning_curve.png` and exits.
"""

from __future__ import annotations

import sys
import threading
import uuid
from dataclasses import dataclass

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from mopac_ros import segments
from mopac_ros.learning import Learner, LearnerConfig
from mopac_ros.node_support import BackgroundExecutor, declare_config
from mopac_ros.segments import SegmentError

RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


@dataclass
class LearnerNodeConfig:
    init_from: str = ""
    """run folder to warm-start from when run_dir has no checkpoint (e.g. offline training)"""
    plot: bool = True
    """write run_dir/learning_curve.png after every evaluation"""


class LearnerNode(Node):
    def __init__(self):
        super().__init__("mopac_learner")
        cfg = declare_config(self, LearnerConfig)
        self.node_cfg = declare_config(self, LearnerNodeConfig)
        self.learner = self._make_learner(cfg)
        self._new_data = threading.Event()
        self._save_requested = threading.Event()
        self._saved = threading.Condition()
        self._save_count = 0
        self.stop = threading.Event()
        self.actions = 0
        self.rejected_observations = 0
        self.session = uuid.uuid4().hex[:8]  # tells the env node this is a new learner process

        self.action_pub = self.create_publisher(Float64MultiArray, "/mopac/action", RELIABLE)
        self.status_pub = self.create_publisher(DiagnosticStatus, "/mopac/learner/status", 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(Float64MultiArray, "/mopac/observation", self.on_observation,
                                 RELIABLE, callback_group=MutuallyExclusiveCallbackGroup())
        self.create_subscription(Float64MultiArray, "/mopac/transition", self.on_transition,
                                 QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE),
                                 callback_group=MutuallyExclusiveCallbackGroup())
        self.create_service(Trigger, "/mopac/save", self.on_save,
                            callback_group=MutuallyExclusiveCallbackGroup())
        self.create_timer(1.0, self.publish_diagnostics)
        self.create_timer(1.0, lambda: self.publish_status({}))

    def _make_learner(self, cfg: LearnerConfig) -> Learner:
        log = self.get_logger()
        if Learner.has_checkpoint(cfg.run_dir):
            learner = Learner.resume(cfg.run_dir, epochs=cfg.epochs)
            log.info(f"resumed from {cfg.run_dir}: {learner.agent.env_steps} env steps, "
                     f"{learner.evaluations} evaluations")
        elif self.node_cfg.init_from:
            learner = Learner.resume(self.node_cfg.init_from, run_dir=cfg.run_dir,
                                     epochs=cfg.epochs)
            log.info(f"warm-started from {self.node_cfg.init_from}: "
                     f"{learner.agent.env_steps} env steps")
        else:
            learner = Learner(cfg)
            log.info(f"new {cfg.algo} learner for {cfg.task} in {cfg.run_dir}")
        return learner

    # -- acting -------------------------------------------------------------------------------
    def on_observation(self, msg: Float64MultiArray) -> None:
        try:
            parts = segments.from_msg(msg, ("obs", "step"),
                                      {"obs": self.learner.cfg.obs_dim, "step": 1})
            deterministic = bool(parts.get("evaluation", [0.0])[0])
            action = self.learner.act(parts["obs"], deterministic)
        except (SegmentError, ValueError) as err:
            self.rejected_observations += 1
            self.get_logger().warning(f"observation rejected: {err}", throttle_duration_sec=2.0)
            return
        self.action_pub.publish(segments.to_msg(segments.pack(
            {"action": action, "step": parts["step"]})))
        self.actions += 1

    # -- learning -----------------------------------------------------------------------------
    def on_transition(self, msg: Float64MultiArray) -> None:
        try:
            parts = segments.from_msg(msg)
        except SegmentError as err:
            self.learner.rejected += 1
            self.get_logger().warning(f"transition rejected: {err}", throttle_duration_sec=2.0)
            return
        if self.learner.observe(parts):
            self._new_data.set()

    def on_save(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._saved:
            target = self._save_count + 1
            self._save_requested.set()
            self._new_data.set()
            ok = self._saved.wait_for(lambda: self._save_count >= target, timeout=300.0)
        response.success = ok
        response.message = str(self.learner.run_dir) if ok else "checkpoint timed out"
        return response

    def train_loop(self) -> None:
        """Train on new data, checkpoint after evaluations and on request, until `stop`, the
        configured number of evaluations, or ROS shutdown (runs beside the executor's threads)."""
        evaluations = self.learner.evaluations
        while not self.stop.is_set() and rclpy.ok():
            if not self._new_data.wait(0.2) and not self.learner.pending:
                continue  # (a resumed checkpoint may hold untrained steps: train them too)
            self._new_data.clear()
            self.publish_status(self.learner.train())
            if self.learner.evaluations > evaluations or self._save_requested.is_set():
                evaluations = self.learner.evaluations
                self._save_requested.clear()
                self.save()
            if self.learner.done:
                self.get_logger().info(f"{self.learner.evaluations} evaluations done")
                self.stop.set()

    def save(self, final: bool = False) -> None:
        """Checkpoint (after logging a pending evaluation if `final`) and plot."""
        if final:
            self.learner.finish()
            path = self.learner.run_dir
        else:
            path = self.learner.save()
        if self.node_cfg.plot and self.learner.evaluations:
            from mopac_core.plot import plot_runs

            plot_runs([self.learner.run_dir], self.learner.run_dir / "learning_curve.png")
        with self._saved:
            self._save_count += 1
            self._saved.notify_all()
        self.get_logger().info(f"checkpoint {path}")

    def publish_status(self, metrics: dict[str, float]) -> None:
        agent = self.learner.agent
        values = {"session": self.session, "epoch": agent.epoch, "env_steps": agent.env_steps,
                  "pending_steps": self.learner.pending, "updates": agent.updates,
                  "evaluations": self.learner.evaluations, **self.learner.metrics, **metrics}
        self.status_pub.publish(DiagnosticStatus(
            name="mopac_learner", message="training" if metrics else "waiting for data",
            hardware_id=self.learner.cfg.algo,
            values=[KeyValue(key=k, value=f"{v:.6g}" if isinstance(v, float) else str(v))
                    for k, v in values.items()]))

    def publish_diagnostics(self) -> None:
        learner = self.learner
        values = {"env_steps": learner.agent.env_steps, "pending_steps": learner.pending,
                  "actions": self.actions, "rejected_transitions": learner.rejected,
                  "rejected_observations": self.rejected_observations,
                  "evaluations": learner.evaluations}
        level = DiagnosticStatus.WARN if learner.rejected or self.rejected_observations else 0
        msg = DiagnosticArray(status=[DiagnosticStatus(
            level=level, name="mopac_learner", hardware_id=learner.cfg.algo,
            message="warming up" if learner.agent.warming_up else "learning",
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)


def main(args: list[str] | None = None) -> None:
    sys.setswitchinterval(5e-4)  # hand the GIL to the acting callback quickly while training
    rclpy.init(args=args)
    node = LearnerNode()
    executor = BackgroundExecutor(node)
    try:
        node.train_loop()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.save(final=True)
        executor.stop()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
