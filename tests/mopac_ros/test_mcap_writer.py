"""The ROS-free MCAP run writer, checked against rosbags and mcap-ros2-support."""

from __future__ import annotations

from collections import Counter

import pytest
import yaml

from mopac_ros import segments
from mopac_ros.recorder.mcap_reader import RunReader
from mopac_ros.recorder.mcap_writer import (
    McapLogError,
    RunWriter,
    Topic,
    WriterConfig,
    message_definition,
)
from tests.mopac_ros.synthetic_runs import T0, write_mixed_run


def test_message_definition_has_every_nested_type():
    text = message_definition("sensor_msgs/msg/Image")
    blocks = text.split("\n" + "=" * 80 + "\n")
    assert "uint8[] data" in blocks[0]
    assert [b.splitlines()[0] for b in blocks[1:]] == ["MSG: std_msgs/Header",
                                                      "MSG: builtin_interfaces/Time"]
    nested = message_definition("diagnostic_msgs/msg/DiagnosticArray")
    assert "MSG: diagnostic_msgs/DiagnosticStatus" in nested
    assert "MSG: diagnostic_msgs/KeyValue" in nested
    assert nested.count("MSG: builtin_interfaces/Time") == 1
    with pytest.raises(McapLogError, match="no definition"):
        message_definition("no_such_msgs/msg/Thing")


def test_run_opens_with_rosbags_and_mcap_ros2(tmp_path):
    from mcap_ros2.reader import read_ros2_messages
    from rosbags.highlevel import AnyReader

    run = tmp_path / "run"
    write_mixed_run(run).close()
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


def test_split_by_size_lists_every_file_in_metadata(tmp_path):
    from mcap_ros2.reader import read_ros2_messages
    from rosbags.highlevel import AnyReader

    run = tmp_path / "split"
    write_mixed_run(run, 400, WriterConfig(chunk_bytes=16_000, max_file_bytes=60_000)).close()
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


def test_writer_refuses_bad_use(tmp_path):
    run = tmp_path / "run"
    writer = write_mixed_run(run, 1)
    with pytest.raises(McapLogError, match="not added"):
        writer.write("/nope", b"", T0)
    with pytest.raises(McapLogError, match="recorded as"):
        writer.add_topic(Topic("/crane/state", "std_msgs/msg/Bool"))
    writer.close()
    with pytest.raises(McapLogError, match="closed"):
        writer.write("/crane/state", b"", T0)
    with pytest.raises(McapLogError, match="already holds a run"):
        RunWriter(run)
    with pytest.raises(McapLogError, match="compression"):
        RunWriter(tmp_path / "other", WriterConfig(compression="brotli"))
