"""Checkpoints: one versioned bundle per run folder, written atomically.

A bundle holds only tensors and plain Python values (dict, list, tuple, str, int, float, bool,
None), so `load` unpickles it with `torch.load(weights_only=True)`: a file that asks for any other
object (and so could run code while unpickling) is refused, never executed. Numpy arrays go in as
tensors (`to_tensors` / `to_numpy`).

What an object saves is declared once, as `Parts`: named parts that each have `state_dict()` and
`load_state_dict(state)` (torch modules and optimisers as they are, plain attributes as `Fields`,
anything else as a `Part` of two functions), all saved and restored the same way.
"""

from __future__ import annotations

import copy
import os
import pickle
import re
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

VERSION = 3
"""1: numpy arrays pickled as numpy objects (refused: loading them runs pickle code); 2: each
loop's own layout (train_config or learner_config, agent state in one dict); 3: `RunFolder`'s
(kind, config, state of the declared parts)"""
FILENAME = "checkpoint.pt"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: missing, truncated, corrupt, of an old or foreign
    format, or made with other settings than requested. The message names the file."""


def save(path: str | Path, bundle: dict[str, Any]) -> Path:
    """Write {'version', **bundle} to `path` (a file, or a folder holding checkpoint.pt)."""
    path = _file(path)
    tmp = path.with_suffix(".tmp")
    torch.save({"version": VERSION, **bundle}, tmp)
    os.replace(tmp, path)  # a crash mid-write leaves the previous checkpoint intact
    return path


def load(path: str | Path) -> dict[str, Any]:
    """The bundle saved at `path` (file or run folder); CheckpointError if it cannot be loaded.
    Nothing in the file is executed: only tensors and plain Python values are unpickled."""
    path = _file(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    if path.stat().st_size == 0:
        raise CheckpointError(f"{path}: empty file (a truncated checkpoint)")
    try:  # torch does not check the records' CRCs: flipped bits would load as wrong weights
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
    except (zipfile.BadZipFile, OSError) as err:
        raise CheckpointError(f"{path}: truncated or corrupt checkpoint ({err})") from None
    if bad is not None:
        raise CheckpointError(f"{path}: corrupt checkpoint (record {bad} fails its CRC check)")
    try:
        bundle = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        raise CheckpointError(f"{path}: {_refusal(str(err))}") from None
    except Exception as err:  # torch raises RuntimeError, EOFError, KeyError... on bad bytes
        raise CheckpointError(f"{path}: truncated or corrupt checkpoint "
                              f"({type(err).__name__}: {_first_sentence(str(err))})") from None
    if not isinstance(bundle, dict) or "version" not in bundle:
        raise CheckpointError(f"{path}: not a MoPAC checkpoint (no version)")
    if bundle["version"] != VERSION:
        raise CheckpointError(f"{path}: checkpoint version {bundle['version']}, this code reads "
                              f"version {VERSION} only: continue that run with the code that "
                              "made it, or start a new one")
    return bundle


class Stateful(Protocol):
    """What a part of a checkpoint is: torch's state_dict protocol."""

    def state_dict(self) -> Any: ...

    def load_state_dict(self, state: Any, /) -> Any: ...


@dataclass(frozen=True)
class Part:
    """A part given by its two functions (e.g. a global RNG: torch.get_rng_state and
    torch.set_rng_state)."""

    state_dict: Callable[[], Any]
    load_state_dict: Callable[[Any], Any]


class Fields:
    """Attributes of `owner` as one part: copies of their values (plain Python values or
    tensors), set back on loading."""

    def __init__(self, owner: object, *names: str):
        self.owner, self.names = owner, names

    def state_dict(self) -> dict[str, Any]:
        return copy.deepcopy({name: getattr(self.owner, name) for name in self.names})

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        for name in self.names:
            setattr(self.owner, name, state[name])


class Parts(dict[str, Stateful]):
    """Named parts, itself a part: its state is each part's `state_dict()` under its name;
    loading gives each part its own, and raises CheckpointError unless the names are the same."""

    def state_dict(self) -> dict[str, Any]:
        return {name: part.state_dict() for name, part in self.items()}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        if set(state) != set(self):
            raise CheckpointError(f"parts {sorted(state)} where {sorted(self)} were expected")
        for name, part in self.items():
            part.load_state_dict(state[name])


def to_tensors(value: Any) -> Any:
    """`value` with every numpy array (and numpy scalar) replaced by a tensor holding a copy,
    inside dicts, lists and tuples: what a weights-only checkpoint can hold. `to_numpy` undoes
    it exactly (numpy scalars come back as 0-d arrays)."""
    if isinstance(value, np.ndarray | np.generic):
        return torch.from_numpy(np.array(value))
    if isinstance(value, dict):
        return {k: to_tensors(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(to_tensors(v) for v in value)
    return value


def to_numpy(value: Any) -> Any:
    """Inverse of `to_tensors`: every tensor as a numpy array."""
    if isinstance(value, torch.Tensor):
        return value.cpu().numpy()
    if isinstance(value, dict):
        return {k: to_numpy(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(to_numpy(v) for v in value)
    return value


def _file(path: str | Path) -> Path:
    path = Path(path)
    return path / FILENAME if path.is_dir() else path


def _refusal(message: str) -> str:
    """Why torch's weights-only unpickler refused a file, in one line."""
    found = re.search(r"Unsupported global: GLOBAL (\S+)", message)
    name = found.group(1) if found else None
    if name and name.startswith("numpy"):
        return (f"old-format checkpoint (version 1, with pickled numpy objects such as {name}): "
                f"refused, since unpickling those could run arbitrary code; this code reads "
                f"version {VERSION}, which holds tensors")
    what = f"a pickled Python object ({name})" if name else "data that is not tensors"
    return (f"refused: holds {what} beyond tensors and plain Python values; unpickling it "
            "could run arbitrary code, so it was not loaded")


def _first_sentence(message: str) -> str:
    line = message.strip().splitlines()[0] if message.strip() else "no detail"
    return line.split(". ")[0].rstrip(".")
