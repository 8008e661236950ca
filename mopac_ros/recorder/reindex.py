"""Repairing a run folder whose writer was killed, like `ros2 bag reindex`. ROS-free."""

from __future__ import annotations

import os
from pathlib import Path

from mcap.records import Channel, Schema

from mopac_ros.recorder.mcap_reader import (
    RunReader,
    channel_topic,
    file_messages,
    file_records,
)
from mopac_ros.recorder.mcap_writer import FileInfo, McapFile, WriterConfig, write_metadata


def reindex(run_dir: str | Path, compression: str = "zstd") -> list[Path]:
    """Make a run folder whole again after a killed writer, like `ros2 bag reindex`.

    Every incomplete file is rewritten with what it holds up to its last completed chunk (plus
    summary and footer), and metadata.yaml is rebuilt from the files. Returns the rewritten
    files.
    """
    reader = RunReader(run_dir)
    rewritten = []
    for path in reader.incomplete():
        tmp = path.with_suffix(".mcap.reindex")
        out = McapFile(tmp, compression, "mopac_ros.recorder.reindex")
        schemas: dict[int, Schema] = {}
        channels: dict[int, str] = {}
        for record in file_records(path):
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                out.add_topic(channel_topic(record, schemas))
                channels[record.id] = record.topic
            else:
                out.write(channels[record.channel_id], record.data, record.log_time,
                          record.publish_time, record.sequence)
                if out.pending_bytes >= WriterConfig.chunk_bytes:
                    out.flush()
        out.close()
        os.replace(tmp, path)
        rewritten.append(path)
    topics = reader.topics()
    files = []
    counts = dict.fromkeys(topics, 0)
    for path in reader.paths:
        info = FileInfo(path.name)
        for msg in file_messages(path):
            info.add(msg.log_time_ns)
            counts[msg.topic] += 1
        files.append(info)
    write_metadata(reader.run_dir, files, list(topics.values()), counts)
    return rewritten
