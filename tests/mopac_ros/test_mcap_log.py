"""The ROS-free MCAP run writer and reader, checked against rosbags and mcap-ros2-support."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Image
from std_msgs.msg import String

from mopac_ros import segments
from mopac_ros.recorder import mcap_log
from mopac_ros.recorder.mcap_log import QosProfile, RunReader, RunWriter, Topic, WriterConfig

T0 = 1_700_000_000_000_000_000
BEST_EFFORT = QosProfile(reliability="best_effort", depth=5)


def transition_bytes(i: int) -> bytes:
    values = {"obs": np.full(3, float(i)), "action": np.array([0.5, -0.5]), "reward": i * 0.1,
              "next_obs": np.full(3, i + 1.0), "step": float(i), "valid": 1.0}
    return serialize_message(segments.to_msg(segments.pack(
        {k: values.get(k, 0.0) for k in segments.TRANSITION})))


def write_run(run: Path, n: int = 100, config: WriterConfig | None = None) -> RunWriter:
    writer = RunWriter(run, config)
    writer.add_topic(Topic("/mopac/transition", "std_msgs/msg/Float64MultiArray",
                           [QosProfile()]))
    writer.add_topic(Topic("/camera/image_raw", "sensor_msgs/msg/Image", [BEST_EFFORT]))
    writer.add_topic(Topic("/crane/state", "std_msgs/msg/String",
                           [QosProfile(durability="transient_local", depth=1)]))
    rng = np.random.default_rng(0)
    for i in range(n):
        t = T0 + i * 50_000_000
        writer.write("/mopac/transition", transition_bytes(i), t)
        if i % 5 == 0:
            pixels = rng.integers(0, 255, 64 * 48 * 3, dtype=np.uint8).tobytes()
            writer.write("/camera/image_raw", serialize_message(
                Image(height=48, width=64, encoding="rgb8", step=192, data=pixels)), t + 1)
        if i % 50 == 0:
            writer.write("/crane/state", serialize_message(String(data=f"idle {i}")), t + 2)
    return writer


def test_message_definition_has_every_nested_type():
    text = mcap_log.message_definition("sensor_msgs/msg/Image")
    blocks = text.split("\n" + "=" * 80 + "\n")
    assert "uint8[] data" in blocks[0]
    assert [b.splitlines()[0] for b in blocks[1:]] == ["MSG: std_msgs/Header",
                                                      "MSG: builtin_interfaces/Time"]
    nested = mcap_log.message_definition("diagnostic_msgs/msg/DiagnosticArray")
    assert "MSG: diagnostic_msgs/DiagnosticStatus" in nested
    assert "MSG: diagnostic_msgs/KeyValue" in nested
    assert nested.count("MSG: builtin_interfaces/Time") == 1
    with pytest.raises(mcap_log.McapLogError, match="no definition"):
        mcap_log.message_definition("no_such_msgs/msg/Thing")


def test_qos_round_trip_and_adaptation():
    q = QosProfile(reliability="best_effort", durability="transient_local", depth=7,
                   deadline_ns=1_500_000_000)
    assert mcap_log.parse_qos_yaml(mcap_log.qos_yaml([q, QosProfile()])) == [q, QosProfile()]
    assert q.to_dict()["deadline"] == {"sec": 1, "nsec": 500_000_000}
    # integers as older rosbag2 versions wrote them
    old = QosProfile.from_dict({"history": 1, "depth": 3, "reliability": 2, "durability": 1,
                                "liveliness": 1})
    assert (old.history, old.reliability, old.durability) == ("keep_last", "best_effort",
                                                              "transient_local")
    mixed = mcap_log.adapted_qos([QosProfile(), BEST_EFFORT], depth=50)
    assert (mixed.reliability, mixed.durability, mixed.depth) == ("best_effort", "volatile", 50)
    latched = mcap_log.adapted_qos([QosProfile(durability="transient_local")] * 2)
    assert (latched.reliability, latched.durability) == ("reliable", "transient_local")


def test_run_opens_with_rosbags_and_mcap_ros2(tmp_path):
    from mcap_ros2.reader import read_ros2_messages
    from rosbags.highlevel import AnyReader

    run = tmp_path / "run"
    write_run(run).close()
    expected = {"/mopac/transition": 100, "/camera/image_raw": 20, "/crane/state": 2}

    with AnyReader([run]) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == expected
        conns = {c.topic: c for c in reader.connections}
        assert conns["/camera/image_raw"].ext.offered_qos_profiles[0].reliability.name == \
            "BEST_EFFORT"
        assert conns["/crane/state"].ext.offered_qos_profiles[0].durability.name == \
            "TRANSIENT_LOCAL"
        steps = [int(segments.from_msg(reader.deserialize(raw, c.msgtype))["step"][0])
                 for c, _, raw in reader.messages([conns["/mopac/transition"]])]
        assert steps == list(range(100))
        assert reader.start_time == T0

    items = list(read_ros2_messages(str(run / "run_0.mcap")))
    assert Counter(i.channel.topic for i in items) == expected
    assert {i.schema.encoding for i in items} == {"ros2msg"}
    assert {i.channel.message_encoding for i in items} == {"cdr"}
    image = next(i.ros_msg for i in items if i.channel.topic == "/camera/image_raw")
    assert (image.width, image.height, len(image.data)) == (64, 48, 64 * 48 * 3)

    meta = yaml.safe_load((run / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert (meta["version"], meta["storage_identifier"], meta["message_count"]) == (9, "mcap",
                                                                                    122)
    assert meta["starting_time"]["nanoseconds_since_epoch"] == T0
    assert meta["duration"]["nanoseconds"] == 99 * 50_000_000  # last message: transition 99
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in meta["topics_with_message_count"]}
    assert counts == expected


def test_reader_yields_raw_and_decoded_messages(tmp_path):
    run = tmp_path / "run"
    write_run(run, 30).close()
    reader = RunReader(run)
    raw = list(reader.messages(["/mopac/transition"]))
    assert [m.log_time_ns for m in raw] == [T0 + i * 50_000_000 for i in range(30)]
    topic, type_name, _, data = raw[3]
    assert (topic, type_name, data) == ("/mopac/transition", "std_msgs/msg/Float64MultiArray",
                                        transition_bytes(3))
    decoded = [msg for _, msg in reader.decoded(["/crane/state"])]
    assert [m.data for m in decoded] == ["idle 0"]
    assert reader.topics()["/camera/image_raw"].qos == [BEST_EFFORT]


def test_split_by_size_lists_every_file_in_metadata(tmp_path):
    from mcap_ros2.reader import read_ros2_messages
    from rosbags.highlevel import AnyReader

    run = tmp_path / "split"
    write_run(run, 400, WriterConfig(chunk_bytes=16_000, max_file_bytes=60_000)).close()
    files = sorted(run.glob("*.mcap"), key=lambda p: int(p.stem.split("_")[-1]))
    meta = yaml.safe_load((run / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert len(files) >= 4
    assert meta["relative_file_paths"] == [p.name for p in files]
    assert [f["message_count"] for f in meta["files"]] == [
        sum(1 for _ in read_ros2_messages(str(p))) for p in files]
    assert sum(f["message_count"] for f in meta["files"]) == meta["message_count"] == 400 + 80 + 8
    assert all(p.stat().st_size < 60_000 + 20_000 for p in files[:-1])
    with AnyReader([run]) as reader:
        assert sum(1 for _ in reader.messages()) == 488
    steps = [int(segments.from_msg(m)["step"][0])
             for _, m in RunReader(run).decoded(["/mopac/transition"])]
    assert steps == list(range(400)), "order kept across files"


def test_killed_writer_leaves_a_readable_prefix_and_reindex_repairs_it(tmp_path):
    from rosbags.highlevel import AnyReader

    run = tmp_path / "killed"
    writer = write_run(run, 300, WriterConfig(chunk_bytes=4_000))
    writer.flush()  # what a SIGKILL leaves: chunks written, no summary, no footer
    path = run / "killed_0.mcap"
    size = path.stat().st_size
    path.write_bytes(path.read_bytes()[: size - 700])  # and the last chunk half written
    reader = RunReader(run)
    assert reader.incomplete() == [path]
    steps = [int(segments.from_msg(m)["step"][0]) for _, m in reader.decoded(["/mopac/transition"])]
    assert 200 < len(steps) < 300
    assert steps == list(range(len(steps)))
    with pytest.raises(Exception, match="magic"):
        AnyReader([run]).open()

    assert mcap_log.reindex(run) == [path]
    assert mcap_log.is_complete(path)
    with AnyReader([run]) as fixed:
        transitions = [c for c in fixed.connections if c.topic == "/mopac/transition"]
        assert transitions[0].msgcount == len(steps)
    meta = yaml.safe_load((run / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["files"][0]["message_count"] == sum(1 for _ in RunReader(run).messages())


def test_writer_refuses_bad_use(tmp_path):
    run = tmp_path / "run"
    writer = write_run(run, 1)
    with pytest.raises(mcap_log.McapLogError, match="not added"):
        writer.write("/nope", b"", T0)
    with pytest.raises(mcap_log.McapLogError, match="recorded as"):
        writer.add_topic(Topic("/crane/state", "std_msgs/msg/Bool"))
    writer.close()
    with pytest.raises(mcap_log.McapLogError, match="closed"):
        writer.write("/crane/state", b"", T0)
    with pytest.raises(mcap_log.McapLogError, match="already holds a run"):
        RunWriter(run)
    with pytest.raises(mcap_log.McapLogError, match="compression"):
        RunWriter(tmp_path / "other", WriterConfig(compression="brotli"))


def test_topic_added_after_messages_is_found(tmp_path):
    run = tmp_path / "late"
    writer = write_run(run, 20, WriterConfig(chunk_bytes=2_000))
    writer.add_topic(Topic("/late", "std_msgs/msg/String", [BEST_EFFORT]))
    writer.write("/late", serialize_message(String(data="late")), T0 + 10**10)
    writer.flush()
    assert "/late" in RunReader(run).topics(), "found by scanning the incomplete file"
    writer.close()
    reader = RunReader(run)
    assert reader.topics()["/late"].qos == [BEST_EFFORT], "found in the summary"
    assert [m.data for _, m in reader.decoded(["/late"])] == ["late"]
