"""The recorder node: raw (serialized CDR) subscriptions to the graph's topics, written with their
receive time to a rosbag2-compatible MCAP run folder (`mopac_ros.recorder.mcap_writer`).

    python -m mopac_ros.recorder --ros-args -p run_dir:=runs/r1 -p topics:="[/mopac/transition]"

With an empty `topics` list it records every topic it discovers (hidden ones excepted), like
`ros2 bag record -a`; it looks for new topics every `discovery_period` s. Each subscription
takes the QoS of the topic's publishers (reliable / transient_local only if all of them offer
it), so it matches sensor-QoS and latched publishers alike. SIGINT or SIGTERM closes the file
cleanly; a SIGKILL loses at most the chunk in progress. Message counts go to /diagnostics.
"""

from __future__ import annotations

import dataclasses
import importlib
import time
from dataclasses import dataclass, field
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.topic_endpoint_info import TopicEndpointInfo

from mopac_ros.recorder.mcap_writer import McapLogError, RunWriter, Topic, WriterConfig
from mopac_ros.recorder.qos import QosProfile, adapted_qos
from ros_support import topics
from ros_support.node import SafeNode, declare_config, run


@dataclass
class RecorderConfig:
    """Parameters of the recorder node (each a read-only ROS parameter)."""

    run_dir: str = ""
    """run folder to create (must not hold a run); empty = runs/recording_YYYYmmdd_HHMMSS"""
    topics: list[str] = field(default_factory=list)
    """topics to record; empty = every topic discovered on the graph"""
    exclude: list[str] = field(default_factory=list)
    """topics never recorded (when recording all)"""
    discovery_period: float = 1.0
    """s between looks for new topics and publishers"""
    queue_depth: int = 100
    """subscription queue depth (at least the publishers' depth) when keep_all is false"""
    keep_all: bool = True
    """keep_all subscription history: nothing is dropped while the recorder catches up after
    a stall (memory grows meanwhile); false = keep_last queue_depth"""
    chunk_bytes: int = 768 * 1024
    """uncompressed MCAP chunk size (bytes) before a chunk is compressed and written"""
    max_chunk_age: float = 2.0
    """s after which a chunk in progress is written anyway (bounds loss on a SIGKILL)"""
    compression: str = "zstd"
    """chunk compression: zstd, lz4 or none"""
    max_file_bytes: int = 0
    """split into a new .mcap file at this size (bytes); 0 = one file"""
    diagnostics_period: float = 1.0
    """s between /diagnostics messages"""


_HISTORY = {HistoryPolicy.KEEP_LAST: "keep_last", HistoryPolicy.KEEP_ALL: "keep_all",
            HistoryPolicy.SYSTEM_DEFAULT: "system_default"}
_RELIABILITY = {ReliabilityPolicy.RELIABLE: "reliable",
                ReliabilityPolicy.BEST_EFFORT: "best_effort",
                ReliabilityPolicy.SYSTEM_DEFAULT: "system_default"}
_DURABILITY = {DurabilityPolicy.VOLATILE: "volatile",
               DurabilityPolicy.TRANSIENT_LOCAL: "transient_local",
               DurabilityPolicy.SYSTEM_DEFAULT: "system_default"}
_LIVELINESS = {LivelinessPolicy.AUTOMATIC: "automatic",
               LivelinessPolicy.MANUAL_BY_TOPIC: "manual_by_topic",
               LivelinessPolicy.SYSTEM_DEFAULT: "system_default"}


def offered_qos(info: TopicEndpointInfo) -> QosProfile:
    """A publisher's offered QoS (from the graph) as a rosbag2 profile."""
    q = info.qos_profile
    return QosProfile(
        history=_HISTORY.get(q.history, "unknown"), depth=q.depth,
        reliability=_RELIABILITY.get(q.reliability, "unknown"),
        durability=_DURABILITY.get(q.durability, "unknown"),
        deadline_ns=q.deadline.nanoseconds, lifespan_ns=q.lifespan.nanoseconds,
        liveliness=_LIVELINESS.get(q.liveliness, "unknown"),
        liveliness_lease_duration_ns=q.liveliness_lease_duration.nanoseconds,
        avoid_ros_namespace_conventions=q.avoid_ros_namespace_conventions)


def rclpy_qos(profile: QosProfile) -> QoSProfile:
    """An rclpy QoSProfile for a subscription or a replay publisher (history, depth,
    reliability, durability)."""
    reliability = {v: k for k, v in _RELIABILITY.items()}[profile.reliability]
    durability = {v: k for k, v in _DURABILITY.items()}[profile.durability]
    history = (HistoryPolicy.KEEP_ALL if profile.history == "keep_all"
               else HistoryPolicy.KEEP_LAST)
    return QoSProfile(history=history, depth=profile.depth, reliability=reliability,
                      durability=durability)


def message_class(type_name: str) -> type:
    """The Python class of `pkg/msg/Type`."""
    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def is_hidden(topic: str) -> bool:
    """ROS hidden topics have a name component starting with `_`."""
    return any(part.startswith("_") for part in topic.split("/"))


class RecorderNode(SafeNode):
    """Raw subscriptions -> RunWriter; graph discovery on a timer; counts on /diagnostics."""

    events_executor = False  # its callbacks take the message info (publication time, sequence)

    def __init__(self):
        super().__init__("recorder")
        self.config = cfg = declare_config(self, RecorderConfig)
        if cfg.discovery_period <= 0 or cfg.diagnostics_period <= 0 or cfg.queue_depth < 1:
            raise ValueError("discovery_period, diagnostics_period and queue_depth must be > 0")
        run_dir = cfg.run_dir or time.strftime("runs/recording_%Y%m%d_%H%M%S")
        self.writer = RunWriter(run_dir, WriterConfig(
            chunk_bytes=cfg.chunk_bytes, max_chunk_age_s=cfg.max_chunk_age,
            compression=cfg.compression, max_file_bytes=cfg.max_file_bytes),
            library="mopac_ros.recorder")
        self.received: dict[str, int] = {}
        self.bytes_written = 0
        self.failed: dict[str, str] = {}
        self.write_error = ""
        self._raw_subs: dict[str, Any] = {}
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                              topics.EVENT_QOS)
        self.create_timer(cfg.discovery_period, self.discover)
        self.create_timer(cfg.diagnostics_period, self.publish_diagnostics)
        self.create_timer(min(1.0, cfg.max_chunk_age), self.flush_if_old)
        self.get_logger().info(
            f"recording {'all topics' if not cfg.topics else cfg.topics} to {run_dir}")
        self.discover()

    def wanted(self, topic: str) -> bool:
        if self.config.topics:
            return topic in self.config.topics
        return not is_hidden(topic) and topic not in self.config.exclude

    def discover(self) -> None:
        """Subscribe to every wanted topic that has a publisher and a single type."""
        for topic, types in self.get_topic_names_and_types():
            if topic in self._raw_subs or topic in self.failed or not self.wanted(topic):
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            if len(types) != 1:
                self._fail(topic, f"has several types {types}")
                continue
            try:
                self._subscribe(topic, types[0], infos)
            except (McapLogError, ImportError, AttributeError, ValueError) as exc:
                self._fail(topic, str(exc))

    def _subscribe(self, topic: str, type_name: str, infos: list[TopicEndpointInfo]) -> None:
        msg_class = message_class(type_name)
        offers = [offered_qos(i) for i in infos]
        type_hash = str(infos[0].topic_type_hash)
        self.writer.add_topic(Topic(topic, type_name, offers,
                                    type_hash if type_hash.startswith("RIHS01") else ""))
        qos = adapted_qos(offers, self.config.queue_depth)
        if self.config.keep_all:
            qos = dataclasses.replace(qos, history="keep_all")
        self.received[topic] = 0
        self._raw_subs[topic] = self.create_subscription(
            msg_class, topic,
            lambda data, info, topic=topic: self.on_message(topic, data, info),
            rclpy_qos(qos), raw=True)
        self.get_logger().info(f"recording {topic} ({type_name}, {qos.reliability}, "
                               f"{qos.durability}, {qos.history} {qos.depth})")

    def _fail(self, topic: str, reason: str) -> None:
        self.failed[topic] = reason
        self.get_logger().error(f"not recording {topic}: {reason}")

    def on_message(self, topic: str, data: bytes, info: dict[str, Any]) -> None:
        """Write one serialized message with its receive time (node clock, ns), then whatever
        else waits in this subscription's queue (one executor wake-up per burst, not per
        message: the executor's per-callback cost is what limits a Python recorder)."""
        self._write(topic, data, info)
        sub = self._raw_subs[topic]
        for _ in range(self.config.queue_depth):
            with sub.handle:
                taken = sub.handle.take_message(sub.msg_type, True)
            if taken is None:
                return
            self._write(topic, *taken)

    def _write(self, topic: str, data: bytes, info: dict[str, Any]) -> None:
        if self.writer.closed or self.write_error:
            return
        try:
            self.writer.write(topic, data, self.get_clock().now().nanoseconds,
                              info.get("source_timestamp") or None,
                              (info.get("publication_sequence_number") or 0) & 0xFFFFFFFF)
        except OSError as exc:
            self._write_failed(exc)
            return
        self.received[topic] += 1
        self.bytes_written += len(data)

    def flush_if_old(self) -> None:
        if not (self.writer.closed or self.write_error):
            try:
                self.writer.flush_if_old()
            except OSError as exc:
                self._write_failed(exc)

    def _write_failed(self, exc: OSError) -> None:
        """Stop writing (the file holds everything up to its last chunk) and say so."""
        self.write_error = f"writing {self.writer.run_dir} failed: {exc}"
        self.get_logger().error(self.write_error + "; recording stopped")

    def publish_diagnostics(self) -> None:
        values = [KeyValue(key="run_dir", value=str(self.writer.run_dir)),
                  KeyValue(key="files", value=str(len(self.writer.files))),
                  KeyValue(key="messages", value=str(sum(self.received.values()))),
                  KeyValue(key="bytes", value=str(self.bytes_written))]
        values += [KeyValue(key=topic, value=str(n)) for topic, n in sorted(self.received.items())]
        level = DiagnosticStatus.WARN if self.failed else DiagnosticStatus.OK
        message = f"recording {len(self._raw_subs)} topics"
        if self.failed:
            message += "; not recording " + ", ".join(sorted(self.failed))
        if self.write_error:
            level, message = DiagnosticStatus.ERROR, self.write_error
        status = DiagnosticStatus(level=level, name="recorder", hardware_id="mcap",
                                  message=message, values=values)
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(array)

    def make_safe(self) -> None:
        """Finish the MCAP file and metadata.yaml, so the run stays readable."""
        if not self.writer.closed:
            try:
                self.writer.close()
            except OSError as exc:
                self._write_failed(exc)
                return
            self.get_logger().info(
                f"closed {self.writer.run_dir}: {sum(self.received.values())} messages")


def main(args: list[str] | None = None) -> None:
    run("recorder", RecorderNode, args, errors=(McapLogError,))  # a run_dir holding a run


if __name__ == "__main__":
    main()
