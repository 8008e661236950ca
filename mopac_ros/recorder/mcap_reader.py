"""Reading rosbag2-compatible MCAP run folders (`mopac_ros.recorder.mcap_writer`'s format, also
rosbag2's mcap storage), ROS-free; files a killed writer left are read up to their last
completed chunk."""

from __future__ import annotations

import os
import re
import struct
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Footer, Message, Schema
from mcap.stream_reader import StreamReader

from mopac_ros.recorder.mcap_writer import (
    MAGIC,
    MESSAGE_ENCODING,
    METADATA_FILE,
    SCHEMA_ENCODING,
    McapLogError,
    Topic,
)
from mopac_ros.recorder.qos import parse_qos_yaml


class RawMessage(NamedTuple):
    """One recorded message: topic, `pkg/msg/Type`, receive time (ns), CDR bytes."""

    topic: str
    type: str
    log_time_ns: int
    data: bytes


def is_complete(path: Path) -> bool:
    """True if an .mcap file ends with its footer and magic (it was closed cleanly)."""
    with path.open("rb") as fh:
        size = fh.seek(0, os.SEEK_END)
        if size < 2 * len(MAGIC):
            return False
        fh.seek(-len(MAGIC), os.SEEK_END)
        return fh.read() == MAGIC


def file_records(path: Path) -> Iterator[Schema | Channel | Message]:
    """Schemas, channels and messages of a file in order, stopping quietly where a killed
    writer's file ends (a partly written chunk is dropped whole)."""
    with path.open("rb") as fh:
        reader = StreamReader(fh, skip_magic=False)
        records = reader.records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except (McapError, EOFError, ValueError, struct.error):  # truncated: stop there
                return
            if isinstance(record, (Schema, Channel, Message)):
                yield record
            elif isinstance(record, Footer):
                return


class RunReader:
    """Reads a run folder written by `RunWriter`, the recorder or rosbag2 (mcap storage).

    Files are taken in the order of metadata.yaml (then any other `*.mcap` by split index);
    incomplete files (killed writer) are read up to their last completed chunk.
    """

    def __init__(self, run_dir: str | Path):
        self.run_dir = Path(run_dir)
        if not self.run_dir.is_dir():
            raise McapLogError(f"{self.run_dir} is not a run folder")
        self.metadata: dict[str, Any] = {}
        meta = self.run_dir / METADATA_FILE
        if meta.exists():
            self.metadata = (yaml.safe_load(meta.read_text()) or {}).get(
                "rosbag2_bagfile_information", {})
        listed = [self.run_dir / p for p in self.metadata.get("relative_file_paths", [])]
        extra = sorted((p for p in self.run_dir.glob("*.mcap") if p not in listed),
                       key=_split_index)
        self.paths = [p for p in listed if p.exists()] + extra
        if not self.paths:
            raise McapLogError(f"no .mcap files in {self.run_dir}")

    def topics(self) -> dict[str, Topic]:
        """Topics of all files (from their channels and schemas: a complete file's summary,
        else a scan of what an incomplete one holds)."""
        out: dict[str, Topic] = {}
        for path in self.paths:
            summary = None
            if is_complete(path):
                with path.open("rb") as fh:
                    summary = make_reader(fh).get_summary()
            if summary is not None:
                schemas, channels = summary.schemas, list(summary.channels.values())
            else:
                records = [r for r in file_records(path) if not isinstance(r, Message)]
                schemas = {r.id: r for r in records if isinstance(r, Schema)}
                channels = [r for r in records if isinstance(r, Channel)]
            for channel in channels:
                out.setdefault(channel.topic, channel_topic(channel, schemas))
        return out

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
        """Raw messages in recorded order, optionally only of `topics`."""
        wanted = set(topics) if topics is not None else None
        for path in self.paths:
            for msg in file_messages(path):
                if wanted is None or msg.topic in wanted:
                    yield msg

    def decoded(self, topics: Iterable[str] | None = None) -> Iterator[tuple[RawMessage, Any]]:
        """(raw message, decoded message) pairs; decoding from the files' own schemas
        (mcap-ros2-support's dynamic CDR decoder, no ROS install needed)."""
        from mcap_ros2.decoder import DecoderFactory

        factory = DecoderFactory()
        decoders: dict[str, Any] = {}
        definitions = {t.type: t.definition for t in self.topics().values()}
        for msg in self.messages(topics):
            decode = decoders.get(msg.type)
            if decode is None:
                schema = Schema(id=len(decoders) + 1, name=msg.type, encoding=SCHEMA_ENCODING,
                                data=definitions[msg.type].encode())
                decode = decoders[msg.type] = factory.decoder_for(MESSAGE_ENCODING, schema)
            yield msg, decode(msg.data)

    def incomplete(self) -> list[Path]:
        """Files without a footer (their writer was killed)."""
        return [p for p in self.paths if not is_complete(p)]


def file_messages(path: Path) -> Iterator[RawMessage]:
    """The messages of one file in order (up to where a killed writer's file ends)."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, tuple[str, str]] = {}
    for record in file_records(path):
        if isinstance(record, Message):
            topic, type_name = channels[record.channel_id]
            yield RawMessage(topic, type_name, record.log_time, record.data)
        elif isinstance(record, Schema):
            schemas[record.id] = record
        else:
            schema = schemas.get(record.schema_id)
            channels[record.id] = (record.topic, schema.name if schema else "")


def _split_index(path: Path) -> tuple[int, str]:
    match = re.search(r"_(\d+)\.mcap$", path.name)
    return (int(match.group(1)) if match else -1, path.name)


def channel_topic(channel: Channel, schemas: dict[int, Schema]) -> Topic:
    """The topic a channel records (`schemas` by id: the file's schemas read so far)."""
    schema = schemas.get(channel.schema_id)
    return Topic(channel.topic, schema.name if schema else "",
                 parse_qos_yaml(channel.metadata.get("offered_qos_profiles", "")),
                 channel.metadata.get("topic_type_hash", ""),
                 schema.data.decode() if schema else "", channel.message_encoding)
