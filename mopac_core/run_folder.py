"""A run folder: config.json, progress.csv and checkpoint.pt of one training run, and its wall
clock over resumed segments. The Gymnasium `Trainer` and the ROS learner's `Learner` each keep
their run in one; what a checkpoint holds besides is the `Parts` they declare. One process trains
in a folder at a time: it holds the folder's lock (`.lock`, an flock the kernel drops when the
process ends, however it ends), and a second is refused before it writes anything."""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from mopac_core import checkpoint
from mopac_core.checkpoint import CheckpointError, Fields, Parts
from mopac_core.logger import CSVLogger

LOCK_FILE = ".lock"
_HELD: dict[Path, tuple[int, int]] = {}  # run folder -> (pid, descriptor holding its lock)


class RunFolderBusy(RuntimeError):
    """Another process trains in the run folder."""


def lock(path: str | Path, wait: float = 0.0) -> None:
    """Take the run folder `path`'s lock for this process (at once if it holds it already),
    retrying for up to `wait` seconds; RunFolderBusy naming the holder's pid if it stays taken.
    Kept until `release` or the process's end. Creates the folder if it is missing."""
    path = Path(path).resolve()
    held = _HELD.get(path)
    if held is not None and held[0] == os.getpid():
        return
    path.mkdir(parents=True, exist_ok=True)
    fd = os.open(path / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    deadline = time.monotonic() + wait
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            break
        except BlockingIOError:
            if time.monotonic() >= deadline:
                holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
                os.close(fd)
                raise RunFolderBusy(
                    f"{path}: another process (pid {holder}) is training in this run folder; "
                    "wait for it to end, stop it, or choose another folder") from None
            time.sleep(0.1)
    os.ftruncate(fd, 0)
    os.pwrite(fd, str(os.getpid()).encode(), 0)
    _HELD[path] = (os.getpid(), fd)


def release(path: str | Path) -> None:
    """Give this process's lock of the run folder `path` back, if it holds it."""
    held = _HELD.pop(Path(path).resolve(), None)
    if held is not None and held[0] == os.getpid():
        os.close(held[1])


class RunFolder:
    """config.json, progress.csv (`log`) and checkpoint.pt (`save`, `load` + `restore`) in `path`.

    `kind` names the loop whose checkpoints these are (another kind's is refused); `config()`
    (JSON values) goes to config.json and into every checkpoint, from which a resume rebuilds the
    loop; `parts` are the rest of the checkpoint. Nothing is written before `start`, which takes
    the folder's lock (`lock`); `release` gives it back."""

    def __init__(self, path: str | Path, kind: str, config: Callable[[], dict[str, Any]],
                 parts: Parts):
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        self.kind, self.config = kind, config
        self.parts = Parts(parts, run=Fields(self, "rows", "wall"))
        self.rows = 0  # rows logged by the run (a resumed one included)
        self.wall = 0.0
        self.logger: CSVLogger | None = None
        self._keep_rows: int | None = None
        self._read: tuple[int, ...] | None = None  # the restored checkpoint file's identity

    @property
    def wall(self) -> float:
        """Seconds the run has been running, summed over its resumed segments."""
        return self._wall_offset + time.monotonic() - self._started

    @wall.setter
    def wall(self, seconds: float) -> None:
        self._wall_offset, self._started = seconds, time.monotonic()

    def start(self) -> None:
        """Take the folder's lock (RunFolderBusy if another process holds it), then, once, write
        config.json and open progress.csv: a new log, or a restored run's first `rows` rows
        (those logged before its checkpoint)."""
        lock(self.path)
        if self._read is not None:  # restored from this folder: is its checkpoint still that?
            read, self._read = self._read, None
            if _identity(self.path / checkpoint.FILENAME) != read:
                self.release()
                raise RunFolderBusy(
                    f"{self.path}: its checkpoint changed after it was read (another process "
                    "trained in this run folder meanwhile); resume it again")
        if self.logger is None:
            (self.path / "config.json").write_text(json.dumps(self.config(), indent=2))
            self.logger = CSVLogger(self.path / "progress.csv", self._keep_rows)

    def release(self) -> None:
        """Give the folder's lock back (another process may then train in it)."""
        release(self.path)

    def log(self, row: Mapping[str, float]) -> dict[str, float]:
        """Append `row` (with `env_steps`) and its `time/wall` and `time/sps` to progress.csv;
        return the row written."""
        wall = self.wall
        row = {**row, "time/wall": wall, "time/sps": row["env_steps"] / max(wall, 1e-9)}
        self.logger.log(row)
        self.rows += 1
        return row

    def save(self) -> Path:
        """Checkpoint the config and every part."""
        return checkpoint.save(self.path, {"kind": self.kind, "config": self.config(),
                                           "state": self.parts.state_dict()})

    def snapshot(self, steps: int) -> Path:
        """Keep a copy of the checkpoint as checkpoint_STEPS.pt (loadable like the checkpoint:
        `checkpoint.load(path)`); the next `save` does not touch it."""
        kept = self.path / f"checkpoint_{steps}.pt"
        tmp = kept.with_suffix(".tmp")
        shutil.copyfile(self.path / checkpoint.FILENAME, tmp)
        os.replace(tmp, kept)
        return kept

    @staticmethod
    def load(source: str | Path, kind: str) -> dict[str, Any]:
        """The checkpoint in the run folder `source` (its `config` tells how to rebuild the
        loop, then `restore`); CheckpointError if it cannot be loaded or is not of `kind`."""
        bundle = checkpoint.load(source)
        if bundle.get("kind") != kind:
            raise CheckpointError(f"{source}: a {bundle.get('kind')} checkpoint, not a {kind} one")
        return bundle

    def restore(self, bundle: Mapping[str, Any], source: str | Path) -> None:
        """Continue the run checkpointed in `bundle` (`load`ed from `source`): every part, the
        row count and wall clock; the log continues if `source` is this folder, else `start`s
        anew."""
        try:
            self.parts.load_state_dict(bundle["state"])
        except CheckpointError as err:
            raise CheckpointError(f"{source}: {err}") from None
        same = Path(source).resolve() == self.path.resolve()
        self._keep_rows = self.rows if same else None
        self._read = _identity(self.path / checkpoint.FILENAME) if same else None


def differences(saved: Mapping[str, Any], requested: Mapping[str, Any]) -> list[str]:
    """`key: checkpoint A, requested B` for every key of `requested` whose value differs from
    `saved`'s (nested dicts compared key by key, named with dots; tuples equal lists)."""
    out = []
    for key, want in requested.items():
        have = saved.get(key)
        if isinstance(want, Mapping) and isinstance(have, Mapping):
            out += [f"{key}.{d}" for d in differences(have, want)]
        elif _plain(have) != _plain(want):
            out.append(f"{key}: checkpoint {have!r}, requested {want!r}")
    return out


def require_same(path: str | Path, saved: Mapping[str, Any], requested: Mapping[str, Any],
                 keep: bool, keep_option: str) -> list[str]:
    """The `differences` of `requested` from the checkpoint's `saved` settings; CheckpointError
    naming them unless `keep` (continue with the checkpoint's settings: `keep_option` says how
    the user asks for that)."""
    found = differences(saved, requested)
    if found and not keep:
        raise CheckpointError(
            f"{path}: the checkpoint was made with other settings than requested: "
            f"{'; '.join(found)}. Resume without changing them, pass {keep_option} to continue "
            "with the checkpoint's settings, or start a new run in another folder")
    return found


def _identity(path: Path) -> tuple[int, ...]:
    """Which file `path` is: a checkpoint saved again (a new file renamed over it) differs."""
    st = path.stat()
    return st.st_ino, st.st_size, st.st_mtime_ns


def _plain(value: Any) -> Any:
    return list(map(_plain, value)) if isinstance(value, list | tuple) else value
