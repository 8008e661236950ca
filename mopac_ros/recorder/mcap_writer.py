"""rosbag2-compatible MCAP run folders, ROS-free: the format and its writer.

A run folder is what `ros2 bag record -s mcap` leaves: `NAME_0.mcap`, `NAME_1.mcap`, ... (split
by size) and a `metadata.yaml` with the `rosbag2_bagfile_information` layout (version 9, Jazzy).
Each file has the MCAP profile `ros2`; a channel per topic with message encoding `cdr` and the
metadata `offered_qos_profiles` (a YAML list, as rosbag2 writes it: `mopac_ros.recorder.qos`); a
schema per type with encoding `ros2msg`, name `pkg/msg/Type` and the full `.msg` text with every
nested type appended after a line of 80 `=` and `MSG: pkg/Type`. Messages go into zstd- (or
lz4-) compressed chunks.

Crash safety: messages are buffered in memory only up to one chunk (`chunk_bytes` or
`max_chunk_age_s`); a finished chunk goes to the operating system at once, so a writer killed
with SIGKILL leaves a file that `mopac_ros.recorder.mcap_reader.RunReader` reads up to its last
completed chunk, and that `mopac_ros.recorder.reindex` turns back into a complete file
(summary, footer, metadata.yaml) like `ros2 bag reindex`.
"""

from __future__ import annotations

import functools
import os
import re
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import yaml
from mcap.exceptions import McapError
from mcap.writer import CompressionType, Writer

from mopac_ros.recorder.qos import YAML_DUMPER, QosProfile, qos_yaml

PROFILE = "ros2"
MESSAGE_ENCODING = "cdr"
SCHEMA_ENCODING = "ros2msg"
METADATA_FILE = "metadata.yaml"
METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
MAGIC = b"\x89MCAP0\r\n"
"""What an MCAP file starts and (when closed cleanly) ends with."""
_SEPARATOR = "=" * 80
_PRIMITIVES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
                         "uint16", "int32", "uint32", "int64", "uint64", "string", "wstring"})
_MESSAGE_OVERHEAD = 31
"""Bytes of an MCAP Message record besides its data (opcode, length, header fields)."""


class McapLogError(RuntimeError):
    """A run folder that cannot be written or read as asked."""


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


class McapFile:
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
                 library: str = "mopac_ros.recorder.mcap_writer"):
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
        self._file: McapFile | None = None
        self._metadata_written = 0.0
        self._open_next()

    def _open_next(self) -> None:
        name = f"{self.run_dir.name}_{len(self.files)}.mcap"
        self._file = McapFile(self.run_dir / name, self.config.compression, self._library)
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

    def _current(self) -> McapFile:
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
    tmp.write_text(yaml.dump({"rosbag2_bagfile_information": info}, Dumper=YAML_DUMPER,
                             sort_keys=False))
    os.replace(tmp, path)
    return path
