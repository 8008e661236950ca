"""The recorder node over real DDS: a publisher process, the recorder process, and the run read
back by two independent readers (rosbags and mcap-ros2-support)."""

from __future__ import annotations

import signal
from collections import Counter
from pathlib import Path

import numpy as np
import yaml

from mopac_ros import segments
from mopac_ros.recorder.mcap_reader import RunReader, is_complete
from mopac_ros.recorder.mcap_writer import RunWriter
from mopac_ros.recorder.reindex import reindex
from tests.ros_helpers import NodeProcess, RosProbe, wait_until

PUBLISHER = str(Path(__file__).with_name("recorder_publisher.py"))
TOPICS = ["/test/joint_states", "/test/transition", "/test/image", "/test/latched"]


def recorder_counts(diagnostics: list) -> dict[str, int]:
    """The per-topic counts of the recorder's newest /diagnostics status."""
    for array in reversed(diagnostics):
        for status in array.status:
            if status.name == "recorder":
                return {kv.key: int(kv.value) for kv in status.values if kv.key.startswith("/")}
    return {}


def reported(diagnostics: list, expected: dict[str, int]):
    counts = recorder_counts(diagnostics)
    return all(counts.get(t, 0) >= n for t, n in expected.items()) and counts


def read_with_rosbags(run: Path) -> tuple[dict, Counter, list]:
    from rosbags.highlevel import AnyReader

    with AnyReader([run]) as reader:
        connections = {c.topic: c for c in reader.connections}
        counts: Counter = Counter()
        transitions = []
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] += 1
            if conn.topic == "/test/transition":
                transitions.append(segments.from_msg(msg, segments.TRANSITION))
    return connections, counts, transitions


def read_with_mcap_ros2(paths: list[Path]) -> Counter:
    from mcap_ros2.reader import read_ros2_messages

    counts: Counter = Counter()
    for path in paths:
        for item in read_ros2_messages(str(path)):
            assert item.schema.encoding == "ros2msg" and item.channel.message_encoding == "cdr"
            assert item.ros_msg is not None
            counts[item.channel.topic] += 1
    return counts


def test_recorded_run_opens_in_rosbags_and_mcap_ros2(ros_domain_id, tmp_path):
    n = 60
    run = tmp_path / "run"
    with RosProbe(ros_domain_id) as probe:
        from diagnostic_msgs.msg import DiagnosticArray

        diagnostics = probe.collect("/diagnostics", DiagnosticArray)
        with NodeProcess("mopac_ros.recorder", ros_domain_id, {
                "run_dir": str(run), "topics": TOPICS, "max_file_bytes": 1_500_000,
                "diagnostics_period": 0.2}) as recorder:
            wait_until(lambda: diagnostics, 60, what="recorder diagnostics")
            # reliable publishers (depth 100): an exact count does not depend on machine load
            with NodeProcess(PUBLISHER, ros_domain_id, {"count": n, "rate": 50.0,
                                                        "best_effort": False}) as pub:
                expected = {"/test/joint_states": n, "/test/transition": n, "/test/image": n,
                            "/test/latched": 1}
                counts = wait_until(lambda: reported(diagnostics, expected), 90,
                                    what=f"recorder reporting {expected}")
                assert counts == expected, pub.output()
            assert recorder.stop(signal.SIGINT) == 0, recorder.output()

    paths = sorted(run.glob("*.mcap"))
    meta = yaml.safe_load((run / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert len(paths) >= 3, "60 images of 230 kB (zstd: ~80 kB each) split at 1.5 MB"
    assert meta["relative_file_paths"] == [f"run_{i}.mcap" for i in range(len(paths))]
    assert sum(f["message_count"] for f in meta["files"]) == meta["message_count"] == 3 * n + 1
    assert all(is_complete(p) for p in paths)

    connections, counts, transitions = read_with_rosbags(run)
    assert counts == expected
    assert [int(t["step"][0]) for t in transitions] == list(range(n))
    np.testing.assert_array_equal(transitions[7]["obs"], np.full(6, 7.0))
    transition_qos = connections["/test/transition"].ext.offered_qos_profiles
    latched_qos = connections["/test/latched"].ext.offered_qos_profiles
    # (DDS discovery does not carry history and depth: rosbag2 records them unknown / 0 too)
    assert transition_qos[0].reliability.name == "RELIABLE"
    assert latched_qos[0].durability.name == "TRANSIENT_LOCAL"
    assert connections["/test/image"].msgtype == "sensor_msgs/msg/Image"
    assert connections["/test/transition"].digest.startswith("RIHS01_")

    assert read_with_mcap_ros2(paths) == expected


def test_sigkill_mid_run_leaves_file_readable_to_last_chunk(ros_domain_id, tmp_path):
    run = tmp_path / "killed"
    with RosProbe(ros_domain_id) as probe:
        from diagnostic_msgs.msg import DiagnosticArray

        diagnostics = probe.collect("/diagnostics", DiagnosticArray)
        recorder = NodeProcess("mopac_ros.recorder", ros_domain_id, {
            "run_dir": str(run), "topics": TOPICS[:3], "chunk_bytes": 4000,
            "max_chunk_age": 0.3, "diagnostics_period": 0.2})
        # 2000 messages at 100 Hz: the recorder is killed long before the publisher is done.
        with recorder, NodeProcess(PUBLISHER, ros_domain_id, {"count": 2000, "rate": 100.0,
                                                              "image_every": 1000}):
            wait_until(lambda: reported(diagnostics, {"/test/transition": 150}), 90,
                       what="150 transitions recorded")
            assert recorder.stop(signal.SIGKILL) == -signal.SIGKILL
        received = recorder_counts(diagnostics)["/test/transition"]

    reader = RunReader(run)
    assert reader.incomplete() == [run / "killed_0.mcap"]
    steps = [int(segments.from_msg(msg, segments.TRANSITION)["step"][0])
             for _, msg in reader.decoded(["/test/transition"])]
    # Chunks of ~4 kB: at most a chunk or two (plus what arrived after the last report) lost.
    assert 100 <= len(steps) <= received + 50
    assert steps == list(range(len(steps))), "a prefix of the reliable stream, nothing skipped"

    # the independent stream reader agrees on what is there
    from mcap.reader import NonSeekingReader

    with (run / "killed_0.mcap").open("rb") as fh:
        seen = 0
        try:
            for _, channel, _ in NonSeekingReader(fh).iter_messages(log_time_order=False):
                seen += channel.topic == "/test/transition"
        except Exception:
            pass
    assert seen == len(steps)

    # reindexed like `ros2 bag reindex`, the run opens with rosbags and mcap-ros2 as well
    assert reindex(run) == [run / "killed_0.mcap"]
    _, counts, transitions = read_with_rosbags(run)
    assert counts["/test/transition"] == len(steps) == len(transitions)
    assert read_with_mcap_ros2([run / "killed_0.mcap"])["/test/transition"] == len(steps)


def test_records_every_discovered_topic_when_list_is_empty(ros_domain_id, tmp_path):
    run = tmp_path / "all"
    with RosProbe(ros_domain_id) as probe:
        from diagnostic_msgs.msg import DiagnosticArray

        diagnostics = probe.collect("/diagnostics", DiagnosticArray)
        with NodeProcess("mopac_ros.recorder", ros_domain_id, {
                "run_dir": str(run), "diagnostics_period": 0.2,
                "discovery_period": 0.5}) as recorder:
            with NodeProcess(PUBLISHER, ros_domain_id, {"count": 20, "rate": 50.0,
                                                        "width": 32, "height": 24}):
                expected = {"/test/joint_states": 1, "/test/transition": 20,
                            "/test/image": 1, "/test/latched": 1}
                wait_until(lambda: reported(diagnostics, expected), 90,
                           what="topics discovered after the recorder started")
                final = recorder_counts(diagnostics)
            assert recorder.stop(signal.SIGTERM) == 0, recorder.output()

    reader = RunReader(run)
    topics = reader.topics()
    assert set(TOPICS) <= set(topics)
    assert "/diagnostics" in topics  # the recorder's own status is on the graph too
    counts = Counter(m.topic for m in reader.messages(TOPICS))
    assert counts["/test/transition"] == 20 and counts["/test/latched"] == 1
    # sensor QoS is best effort: under load a frame may be dropped on the way, never invented
    assert 1 <= counts["/test/joint_states"] <= 20 and 1 <= counts["/test/image"] <= 20
    assert counts["/test/image"] >= final["/test/image"]
    assert topics["/test/joint_states"].qos[0].reliability == "best_effort"


def test_refuses_a_folder_that_holds_a_run(ros_domain_id, tmp_path):
    RunWriter(tmp_path / "old").close()
    recorder = NodeProcess("mopac_ros.recorder", ros_domain_id, {"run_dir": str(tmp_path / "old")})
    assert recorder.proc.wait(60) == 1
    assert "already holds a run" in recorder.output()
    recorder.stop()
    assert sorted(p.name for p in (tmp_path / "old").iterdir()) == ["metadata.yaml", "old_0.mcap"]
