"""The ROS-free MCAP run reader: raw and decoded messages, topics of complete and killed files."""

from __future__ import annotations

from rclpy.serialization import serialize_message
from std_msgs.msg import String

from mopac_ros.recorder.mcap_reader import RunReader
from mopac_ros.recorder.mcap_writer import Topic, WriterConfig
from tests.mopac_ros.synthetic_runs import BEST_EFFORT, T0, transition_bytes, write_mixed_run


def test_reader_yields_raw_and_decoded_messages(tmp_path):
    run = tmp_path / "run"
    write_mixed_run(run, 30).close()
    reader = RunReader(run)
    raw = list(reader.messages(["/mopac/transition"]))
    assert [m.log_time_ns for m in raw] == [T0 + i * 50_000_000 for i in range(30)]
    topic, type_name, _, data = raw[3]
    assert (topic, type_name, data) == ("/mopac/transition", "std_msgs/msg/Float64MultiArray",
                                        transition_bytes(3))
    decoded = [msg for _, msg in reader.decoded(["/crane/state"])]
    assert [m.data for m in decoded] == ["idle 0"]
    assert reader.topics()["/camera/image_raw"].qos == [BEST_EFFORT]


def test_topic_added_after_messages_is_found(tmp_path):
    run = tmp_path / "late"
    writer = write_mixed_run(run, 20, WriterConfig(chunk_bytes=2_000))
    writer.add_topic(Topic("/late", "std_msgs/msg/String", [BEST_EFFORT]))
    writer.write("/late", serialize_message(String(data="late")), T0 + 10**10)
    writer.flush()
    assert "/late" in RunReader(run).topics(), "found by scanning the incomplete file"
    writer.close()
    reader = RunReader(run)
    assert reader.topics()["/late"].qos == [BEST_EFFORT], "found in the summary"
    assert [m.data for _, m in reader.decoded(["/late"])] == ["late"]
