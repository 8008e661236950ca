"""Learner node: answers `/mopac/observation` with `/mopac/action` from the current policy, and
trains (model fit, MPR, SAC: the mopac_core agents) on the `/mopac/transition`s it receives in a
child process (`mopac_ros.learner.training_process`), so acting never waits for training.

    python -m mopac_ros.learner --ros-args -p algo:=mopac -p run_dir:=runs/sim -p epochs:=10

On start it resumes from `run_dir`'s checkpoint if there is one (or warm-starts from
`init_from`, e.g. an offline-trained run). It checkpoints after every logged evaluation, on
`/mopac/save` and on shutdown, publishes `/mopac/learner/status` and `/diagnostics`, and after
`epochs` evaluations (if set) saves, writes `learning_curve.png` and exits.
"""

from __future__ import annotations

import uuid
from dataclasses import dataclass

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from mopac_ros import segments
from mopac_ros.learner.learning import LearnerConfig
from mopac_ros.learner.training_process import TrainingProcess
from mopac_ros.segments import SegmentError
from ros_support import topics
from ros_support.node import SafeNode, declare_config, run


@dataclass
class LearnerNodeConfig:
    init_from: str = ""
    """run folder to warm-start from when run_dir has no checkpoint (e.g. offline training)"""
    plot: bool = True
    """write run_dir/learning_curve.png after every evaluation"""
    train_niceness: int = 10
    """nice increment of the training process, so acting wins the CPU on a busy machine"""
    train_when_idle: float = 0.0
    """> 0: train only after no transition came for this many seconds (wall), i.e. while the env
    node holds the hand at an epoch end (`wait_for_training`): the paper's robot protocol,
    training never competes with acting; 0: train as data arrives"""


class LearnerNode(SafeNode):
    def __init__(self):
        super().__init__("mopac_learner")
        cfg = declare_config(self, LearnerConfig)
        self.node_cfg = declare_config(self, LearnerNodeConfig)
        self.trainer = TrainingProcess(
            cfg, self.node_cfg.init_from, self.node_cfg.train_niceness, self.node_cfg.plot,
            log=self.get_logger().info, train_when_idle=self.node_cfg.train_when_idle)
        self.algo = cfg.algo
        self.session = uuid.uuid4().hex[:8]  # tells the env node this is a new learner process
        self.actions = 0
        self.rejected_observations = 0
        self.rejected_transitions = 0

        self.action_pub = self.create_publisher(Float64MultiArray, topics.ACTION, topics.STEP_QOS)
        self.status_pub = self.create_publisher(DiagnosticStatus, topics.LEARNER_STATUS,
                                                topics.EVENT_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                              topics.EVENT_QOS)
        # acting runs on the executor's own thread (no hand-over to a pool thread); the rest,
        # /mopac/save included (it waits for the training process), on pool threads
        self.acting = MutuallyExclusiveCallbackGroup()
        self.inline = (self.acting,)
        self.create_subscription(Float64MultiArray, topics.OBSERVATION, self.on_observation,
                                 topics.STEP_QOS, callback_group=self.acting)
        self.create_subscription(Float64MultiArray, topics.TRANSITION, self.on_transition,
                                 topics.TRANSITION_QUEUE_QOS,
                                 callback_group=MutuallyExclusiveCallbackGroup())
        self.create_service(Trigger, topics.SAVE, self.on_save,
                            callback_group=MutuallyExclusiveCallbackGroup())
        self.create_timer(0.2, self.publish_status)
        self.create_timer(1.0, self.publish_diagnostics)

    def on_observation(self, msg: Float64MultiArray) -> None:
        try:
            parts = segments.from_msg(msg, ("obs", "step"),
                                      {"obs": self.trainer.obs_dim, "step": 1})
            deterministic = bool(parts.get("evaluation", [0.0])[0])
            action = self.trainer.act(parts["obs"], deterministic)
        except (SegmentError, ValueError) as err:
            self.rejected_observations += 1
            self.get_logger().warning(f"observation rejected: {err}", throttle_duration_sec=2.0)
            return
        self.action_pub.publish(segments.to_msg(segments.pack(
            {"action": action, "step": parts["step"]})))
        self.actions += 1

    def on_transition(self, msg: Float64MultiArray) -> None:
        try:
            self.trainer.observe(segments.from_msg(msg))
        except SegmentError as err:
            self.rejected_transitions += 1
            self.get_logger().warning(f"transition rejected: {err}", throttle_duration_sec=2.0)

    def on_save(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success = self.trainer.save()
        response.message = "checkpoint written" if response.success else "checkpoint timed out"
        return response

    def publish_status(self) -> None:
        """Latest training figures; `session`, `env_steps` and `pending_steps` are what the env
        node's end-of-epoch wait reads."""
        status = self.trainer.status
        values = {"session": self.session, **status}
        self.status_pub.publish(DiagnosticStatus(
            name="mopac_learner", hardware_id=self.algo,
            message="warming up" if status.get("warming_up") else "learning",
            values=[KeyValue(key=k, value=f"{v:.6g}" if isinstance(v, float) else str(v))
                    for k, v in values.items()]))

    def publish_diagnostics(self) -> None:
        status = self.trainer.status
        rejected = (self.rejected_transitions + status.get("rejected_transitions", 0)
                    + self.rejected_observations)
        values = {"env_steps": status.get("env_steps"), "pending_steps": status.get(
            "pending_steps"), "actions": self.actions, "rejected_observations":
            self.rejected_observations, "rejected_transitions": self.rejected_transitions
            + status.get("rejected_transitions", 0), "evaluations": status.get("evaluations"),
            "training_process": "alive" if self.trainer.process.is_alive() else "exited"}
        level = DiagnosticStatus.WARN if rejected else DiagnosticStatus.OK
        if not self.trainer.process.is_alive() and not status.get("done"):
            level = DiagnosticStatus.ERROR
        msg = DiagnosticArray(status=[DiagnosticStatus(
            level=level, name="mopac_learner", hardware_id=self.algo,
            message="warming up" if status.get("warming_up") else "learning",
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)

    def train(self) -> int:
        """Wait (main thread) until the training process is done: exit code 0, or 1 if it
        died."""
        self.get_logger().info("ready: acting on /mopac/observation")
        while rclpy.ok() and not self.trainer.done.wait(0.2):
            pass
        if self.trainer.closed.is_set() and not self.trainer.status.get("done"):
            self.get_logger().error("the training process died")
            return 1
        if self.trainer.done.is_set():
            self.get_logger().info(f"{self.trainer.status.get('evaluations')} evaluations done")
        return 0

    def make_safe(self) -> None:
        """Stop the training process, which saves its checkpoint first."""
        self.trainer.stop()
        self.get_logger().info("training process stopped; checkpoint saved")


def main(args: list[str] | None = None) -> None:
    # ValueError while starting: e.g. a corrupt checkpoint, or one made with other settings
    run("mopac_learner", LearnerNode, args, threads=3, loop=LearnerNode.train)


if __name__ == "__main__":
    main()
