"""Repairing a killed writer's run, checked against rosbags."""

from __future__ import annotations

import pytest
import yaml

from mopac_ros import segments
from mopac_ros.recorder.mcap_reader import RunReader, is_complete
from mopac_ros.recorder.mcap_writer import WriterConfig
from mopac_ros.recorder.reindex import reindex
from tests.mopac_ros.synthetic_runs import write_mixed_run


def test_killed_writer_leaves_a_readable_prefix_and_reindex_repairs_it(tmp_path):
    from rosbags.highlevel import AnyReader

    run = tmp_path / "killed"
    writer = write_mixed_run(run, 300, WriterConfig(chunk_bytes=4_000))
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

    assert reindex(run) == [path]
    assert is_complete(path)
    with AnyReader([run]) as fixed:
        transitions = [c for c in fixed.connections if c.topic == "/mopac/transition"]
        assert transitions[0].msgcount == len(steps)
    meta = yaml.safe_load((run / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["files"][0]["message_count"] == sum(1 for _ in RunReader(run).messages())
