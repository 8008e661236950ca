"""rosbag2-compatible MCAP run folders, ROS-free: a writer, a reader and a reindexer.

A run folder is what `ros2 bag record -s mcap` leaves: `NAME_0.mcap`, `NAME_1.mcap`, ... (split
by size) and a `metadata.yaml` with the `rosbag2_bagfile_information` layout (version 9, Jazzy).
Each file has the MCAP profile `ros2`; a channel per topic with message encoding `cdr` and the
metadata `offered_qos_profiles` (a YAML list, as rosbag2 writes it); a schema per type with
encoding `ros2msg`, name `pkg/msg/Type` and the full `.msg` text with every nested type appended
after a line of 80 `=` and `MSG: pkg/Type`. Messages go into zstd- (or lz4-) compressed chunks.

Crash safety: messages are buffered in memory only up to one chunk (`chunk_bytes` or
`max_chunk_age_s`); a finished chunk goes to the operating system at once, so a writer killed
with SIGKILL leaves a file that `RunReader` reads up to its last completed chunk, and that
`reindex` turns back into a complete file (summary, footer, metadata.yaml) like
`ros2 bag reindex`.
"""

from __future__ import annotations

import functools
import os
import re
import struct
import sys
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, NamedTuple

import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Footer, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

PROFILE = "ros2"
MESSAGE_ENCODING = "cdr"
SCHEMA_ENCODING = "ros2msg"
METADATA_FILE = "metadata.yaml"
METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
DURATION_INFINITE_NS = 2**63 - 1
"""RMW_DURATION_INFINITE: rosbag2 writes it as sec 9223372036, nsec 854775807."""
_MAGIC = b"\x89MCAP0\r\n"
_SEPARATOR = "=" * 80
_PRIMITIVES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
                         "uint16", "int32", "uint32", "int64", "uint64", "string", "wstring"})
_YAML_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
_MESSAGE_OVERHEAD = 31
"""Bytes of an MCAP Message record besides its data (opcode, length, header fields)."""


class McapLogError(RuntimeError):
    """A run folder that cannot be written or read as asked."""


# ----------------------------------------------------------------------------- QoS


@dataclass(frozen=True)
class QosProfile:
    """One offered QoS profile in rosbag2's YAML form. Durations in ns."""

    history: str = "keep_last"
    """keep_last, keep_all, system_default or unknown."""
    depth: int = 10
    reliability: str = "reliable"
    """reliable, best_effort, system_default or unknown."""
    durability: str = "volatile"
    """volatile, transient_local, system_default or unknown."""
    deadline_ns: int = DURATION_INFINITE_NS
    lifespan_ns: int = DURATION_INFINITE_NS
    liveliness: str = "automatic"
    """automatic, manual_by_topic, system_default or unknown."""
    liveliness_lease_duration_ns: int = DURATION_INFINITE_NS
    avoid_ros_namespace_conventions: bool = False

    def to_dict(self) -> dict[str, Any]:
        """The profile as rosbag2 writes it (enums as lower-case names, durations sec/nsec)."""
        return {
            "history": self.history, "depth": self.depth, "reliability": self.reliability,
            "durability": self.durability, "deadline": _duration(self.deadline_ns),
            "lifespan": _duration(self.lifespan_ns), "liveliness": self.liveliness,
            "liveliness_lease_duration": _duration(self.liveliness_lease_duration_ns),
            "avoid_ros_namespace_conventions": self.avoid_ros_namespace_conventions,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> QosProfile:
        """Inverse of `to_dict`; also reads the integer enums of older rosbag2 versions."""
        names = {"history": ("system_default", "keep_last", "keep_all", "unknown"),
                 "reliability": ("system_default", "reliable", "best_effort", "unknown"),
                 "durability": ("system_default", "transient_local", "volatile", "unknown"),
                 "liveliness": ("system_default", "automatic", "", "manual_by_topic",
                                "unknown")}

        def enum(key: str) -> str:
            value = d.get(key, getattr(cls, key))
            return names[key][value] if isinstance(value, int) else str(value).lower()

        def ns(key: str) -> int:
            v = d.get(key)
            return DURATION_INFINITE_NS if v is None else int(v["sec"]) * 10**9 + int(v["nsec"])

        return cls(enum("history"), int(d.get("depth", 0)), enum("reliability"),
                   enum("durability"), ns("deadline"), ns("lifespan"), enum("liveliness"),
                   ns("liveliness_lease_duration"),
                   bool(d.get("avoid_ros_namespace_conventions", False)))


def _duration(ns: int) -> dict[str, int]:
    return {"sec": ns // 10**9, "nsec": ns % 10**9}


def qos_yaml(profiles: Sequence[QosProfile]) -> str:
    """The `offered_qos_profiles` channel metadata: a YAML list of profiles."""
    return yaml.dump([p.to_dict() for p in profiles], Dumper=_YAML_DUMPER, sort_keys=False)


def parse_qos_yaml(text: str) -> list[QosProfile]:
    """Inverse of `qos_yaml` (an empty string gives an empty list)."""
    return [QosProfile.from_dict(d) for d in yaml.safe_load(text) or []]


def adapted_qos(offers: Sequence[QosProfile], depth: int = 100) -> QosProfile:
    """The QoS that matches every offering publisher: a recorder subscribes with it, a replay
    publishes with it.

    Reliable and transient_local only if every publisher offers it (a reliable subscription
    does not match a best-effort publisher); keep_last with `depth` (a queue for bursts).
    """
    if not offers:
        return QosProfile(depth=depth)
    reliable = all(q.reliability == "reliable" for q in offers)
    latched = all(q.durability == "transient_local" for q in offers)
    return QosProfile(depth=max(depth, *(q.depth for q in offers)),
                      reliability="reliable" if reliable else "best_effort",
                      durability="transient_local" if latched else "volatile")


# ----------------------------------------------------------------------------- definitions


def interface_prefixes() -> list[Path]:
    """Install prefixes holding `share/<pkg>/msg/*.msg`: AMENT_PREFIX_PATH, this Python's
    prefix (the ROS pip wheels install there), /opt/ros/jazzy."""
    paths = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    return [*paths, Path(sys.prefix), Path("/opt/ros") / ROS_DISTRO]


def _split_type(type_name: str, package: str = "") -> tuple[str, str]:
    """`pkg/msg/Type`, `pkg/Type` or (inside `package`) `Type` -> (pkg, Type)."""
    parts = type_name.split("/")
    if len(parts) == 1:
        return ("std_msgs", "Header") if parts[0] == "Header" else (package, parts[0])
    return parts[0], parts[-1]


@functools.lru_cache(maxsize=256)
def _msg_text(package: str, name: str) -> str:
    for prefix in interface_prefixes():
        path = prefix / "share" / package / "msg" / f"{name}.msg"
        if path.is_file():
            return path.read_text()
    raise McapLogError(f"no definition of {package}/msg/{name} under "
                       f"{[str(p) for p in interface_prefixes()]} (is the package installed?)")


def _dependencies(package: str, text: str) -> list[tuple[str, str]]:
    deps = []
    for line in text.splitlines():
        tokens = line.split("#", 1)[0].split()
        if not tokens:
            continue
        base = re.split(r"\[|<=", tokens[0])[0]
        if base not in _PRIMITIVES:
            deps.append(_split_type(base, package))
    return deps


@functools.lru_cache(maxsize=256)
def message_definition(type_name: str) -> str:
    """Full `ros2msg` text of `pkg/msg/Type`: its `.msg` file, then every nested type (depth
    first, each once) after a line of 80 `=` and `MSG: pkg/Type`, as rosbag2 writes it."""
    package, name = _split_type(type_name)
    text = _msg_text(package, name)
    seen = {(package, name)}
    parts = [text]

    def append(pkg: str, body: str) -> None:
        for dep in _dependencies(pkg, body):
            if dep not in seen:
                seen.add(dep)
                dep_text = _msg_text(*dep)
                parts.append(f"\n{_SEPARATOR}\nMSG: {dep[0]}/{dep[1]}\n{dep_text}")
                append(dep[0], dep_text)

    append(package, text)
    return "".join(parts)


# ----------------------------------------------------------------------------- writer


@dataclass
class Topic:
    """A recorded topic: what rosbag2 keeps as topic metadata."""

    name: str
    type: str
    """`pkg/msg/Type`."""
    qos: list[QosProfile] = field(default_factory=list)
    """The publishers' offered profiles."""
    type_hash: str = ""
    """RIHS01_... type description hash, when known."""
    definition: str = ""
    """Full ros2msg text; looked up from the installed interfaces when empty."""
    serialization_format: str = MESSAGE_ENCODING


@dataclass
class WriterConfig:
    """How a run folder is written."""

    chunk_bytes: int = 768 * 1024
    """Uncompressed chunk size before a chunk is compressed and written (rosbag2's default)."""
    max_chunk_age_s: float = 2.0
    """A chunk older than this is written at the next message or `flush()`: bounds what a
    SIGKILL can lose on quiet topics."""
    compression: str = "zstd"
    """zstd, lz4 or none (per-chunk MCAP compression, like rosbag2's mcap storage)."""
    max_file_bytes: int = 0
    """Split into a new file when the current one reaches this size; 0 = never."""
    metadata_period_s: float = 1.0
    """metadata.yaml is rewritten after a chunk at most this often (and at each split/close)."""


@dataclass
class FileInfo:
    """Per-file statistics for metadata.yaml."""

    path: str
    """Relative to the run folder."""
    message_count: int = 0
    start_ns: int | None = None
    end_ns: int = 0

    def add(self, log_time_ns: int) -> None:
        self.message_count += 1
        self.start_ns = log_time_ns if self.start_ns is None else min(self.start_ns, log_time_ns)
        self.end_ns = max(self.end_ns, log_time_ns)


_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}


class _McapFile:
    """One `.mcap` file written with manual chunking, each finished chunk pushed to the OS."""

    def __init__(self, path: Path, compression: str, library: str):
        if compression not in _COMPRESSION:
            raise McapLogError(f"compression {compression!r} is not one of {list(_COMPRESSION)}")
        self.path = path
        self._fh: IO[bytes] = path.open("wb")
        try:
            # chunk_size is never reached: chunks are cut by `flush()`, so their size is known.
            self._mcap = Writer(self._fh, chunk_size=2**62,
                                compression=_COMPRESSION[compression])
        except McapError as exc:
            self._fh.close()
            raise McapLogError(f"{compression} compression unavailable ({exc}); install "
                               "zstandard or lz4, or use compression none") from exc
        self._mcap.start(profile=PROFILE, library=library)
        self._fh.flush()
        self._schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.pending_bytes = 0
        self.chunk_started = 0.0

    def add_topic(self, topic: Topic) -> None:
        if topic.type not in self._schemas:
            text = topic.definition or message_definition(topic.type)
            self._schemas[topic.type] = self._mcap.register_schema(
                topic.type, SCHEMA_ENCODING, text.encode())
        metadata = {"offered_qos_profiles": qos_yaml(topic.qos)}
        if topic.type_hash:
            metadata["topic_type_hash"] = topic.type_hash
        self.channels[topic.name] = self._mcap.register_channel(
            topic.name, topic.serialization_format, self._schemas[topic.type], metadata)

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int,
              sequence: int) -> None:
        if not self.pending_bytes:
            self.chunk_started = time.monotonic()
        self._mcap.add_message(self.channels[topic], log_time_ns, data, publish_time_ns,
                               sequence)
        self.pending_bytes += len(data) + _MESSAGE_OVERHEAD

    def size(self) -> int:
        """Bytes on disk plus the (uncompressed) chunk in progress."""
        return self._fh.tell() + self.pending_bytes

    def flush(self) -> None:
        """Compress and write the chunk in progress; hand it to the OS."""
        self._mcap.flush()
        self.pending_bytes = 0

    def close(self) -> None:
        self._mcap.finish()
        self._fh.close()


class RunWriter:
    """Writes a rosbag2-compatible MCAP run folder.

    `add_topic` once per topic, then `write` raw CDR messages with their receive time; `close`
    (or the context manager) finishes the last file and writes metadata.yaml. The folder must
    not hold a run already.
    """

    def __init__(self, run_dir: str | Path, config: WriterConfig | None = None,
                 library: str = "mopac_ros.recorder.mcap_log"):
        self.run_dir = Path(run_dir)
        self.config = config or WriterConfig()
        if self.run_dir.exists() and (any(self.run_dir.glob("*.mcap"))
                                      or (self.run_dir / METADATA_FILE).exists()):
            raise McapLogError(f"{self.run_dir} already holds a run; choose a new folder")
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._library = library
        self.topics: dict[str, Topic] = {}
        self.counts: dict[str, int] = {}
        self.files: list[FileInfo] = []
        self._file: _McapFile | None = None
        self._metadata_written = 0.0
        self._open_next()

    def _open_next(self) -> None:
        name = f"{self.run_dir.name}_{len(self.files)}.mcap"
        self._file = _McapFile(self.run_dir / name, self.config.compression, self._library)
        self.files.append(FileInfo(name))
        for topic in self.topics.values():
            self._file.add_topic(topic)
        self._write_metadata()

    def _write_metadata(self) -> None:
        write_metadata(self.run_dir, self.files, list(self.topics.values()), self.counts)
        self._metadata_written = time.monotonic()

    def add_topic(self, topic: Topic) -> None:
        """Register a topic (idempotent for the same type; a type change is an error)."""
        known = self.topics.get(topic.name)
        if known is not None:
            if known.type != topic.type:
                raise McapLogError(f"{topic.name} is recorded as {known.type}, not {topic.type}")
            return
        if not topic.definition:
            topic.definition = message_definition(topic.type)
        self._current().add_topic(topic)
        self.topics[topic.name] = topic
        self.counts[topic.name] = 0

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None, sequence: int = 0) -> None:
        """Append one serialized message (CDR bytes) of a registered topic. Times in ns."""
        if topic not in self.topics:
            raise McapLogError(f"topic {topic} was not added")
        file = self._current()
        file.write(topic, bytes(data), log_time_ns,
                   log_time_ns if publish_time_ns is None else publish_time_ns, sequence)
        self.counts[topic] += 1
        self.files[-1].add(log_time_ns)
        cfg = self.config
        if cfg.max_file_bytes and file.size() >= cfg.max_file_bytes:
            self._split()
        elif (file.pending_bytes >= cfg.chunk_bytes
              or time.monotonic() - file.chunk_started >= cfg.max_chunk_age_s):
            self.flush()

    def flush(self) -> None:
        """Write the chunk in progress now; update metadata.yaml if it is older than
        `metadata_period_s`."""
        file = self._current()
        if file.pending_bytes:
            file.flush()
            if time.monotonic() - self._metadata_written >= self.config.metadata_period_s:
                self._write_metadata()

    def flush_if_old(self) -> None:
        """`flush()` if the chunk in progress is older than `max_chunk_age_s` (for a timer)."""
        file = self._current()
        if file.pending_bytes and time.monotonic() - file.chunk_started >= \
                self.config.max_chunk_age_s:
            self.flush()

    def _split(self) -> None:
        self._current().close()
        self._open_next()

    def _current(self) -> _McapFile:
        if self._file is None:
            raise McapLogError(f"run writer of {self.run_dir} is closed")
        return self._file

    @property
    def closed(self) -> bool:
        return self._file is None

    def close(self) -> None:
        """Finish the current file (summary and footer) and write metadata.yaml."""
        if self._file is not None:
            self._file.close()
            self._file = None
            self._write_metadata()

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_metadata(run_dir: Path, files: Sequence[FileInfo], topics: Sequence[Topic],
                   counts: dict[str, int]) -> Path:
    """Write `metadata.yaml` (rosbag2_bagfile_information, version 9) atomically."""
    starts = [f.start_ns for f in files if f.start_ns is not None]
    start = min(starts) if starts else 0
    end = max((f.end_ns for f in files if f.message_count), default=start)
    info = {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": end - start},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(f.message_count for f in files),
        "topics_with_message_count": [
            {"topic_metadata": {"name": t.name, "type": t.type,
                                "serialization_format": t.serialization_format,
                                "offered_qos_profiles": [q.to_dict() for q in t.qos],
                                "type_description_hash": t.type_hash},
             "message_count": counts.get(t.name, 0)}
            for t in topics],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f.path for f in files],
        "files": [{"path": f.path,
                   "starting_time": {"nanoseconds_since_epoch": f.start_ns or 0},
                   "duration": {"nanoseconds": f.end_ns - f.start_ns if f.message_count else 0},
                   "message_count": f.message_count} for f in files],
        "custom_data": None,
        "ros_distro": ROS_DISTRO,
    }
    path = Path(run_dir) / METADATA_FILE
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(yaml.dump({"rosbag2_bagfile_information": info}, Dumper=_YAML_DUMPER,
                             sort_keys=False))
    os.replace(tmp, path)
    return path


# ----------------------------------------------------------------------------- reader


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
        if size < 2 * len(_MAGIC):
            return False
        fh.seek(-len(_MAGIC), os.SEEK_END)
        return fh.read() == _MAGIC


def _records(path: Path) -> Iterator[Schema | Channel | Message]:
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
                records = [r for r in _records(path) if not isinstance(r, Message)]
                schemas = {r.id: r for r in records if isinstance(r, Schema)}
                channels = [r for r in records if isinstance(r, Channel)]
            for channel in channels:
                out.setdefault(channel.topic, _topic(channel, schemas))
        return out

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
        """Raw messages in recorded order, optionally only of `topics`."""
        wanted = set(topics) if topics is not None else None
        for path in self.paths:
            for msg in _file_messages(path):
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


def _file_messages(path: Path) -> Iterator[RawMessage]:
    schemas: dict[int, Schema] = {}
    channels: dict[int, tuple[str, str]] = {}
    for record in _records(path):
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


def _topic(channel: Channel, schemas: dict[int, Schema]) -> Topic:
    schema = schemas.get(channel.schema_id)
    return Topic(channel.topic, schema.name if schema else "",
                 parse_qos_yaml(channel.metadata.get("offered_qos_profiles", "")),
                 channel.metadata.get("topic_type_hash", ""),
                 schema.data.decode() if schema else "", channel.message_encoding)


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
        out = _McapFile(tmp, compression, "mopac_ros.recorder.mcap_log reindex")
        schemas: dict[int, Schema] = {}
        channels: dict[int, str] = {}
        for record in _records(path):
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                out.add_topic(_topic(record, schemas))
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
        for msg in _file_messages(path):
            info.add(msg.log_time_ns)
            counts[msg.topic] += 1
        files.append(info)
    write_metadata(reader.run_dir, files, list(topics.values()), counts)
    return rewritten
