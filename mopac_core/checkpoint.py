"""Checkpoints: one versioned bundle per run folder, written atomically.

A bundle holds only tensors and plain Python values (dict, list, tuple, str, int, float, bool,
None), so `load` unpickles it with `torch.load(weights_only=True)`: a file that asks for any other
object (and so could run code while unpickling) is refused, never executed. Numpy arrays go in as
tensors (`to_tensors` / `to_numpy`).
"""

from __future__ import annotations

import os
import pickle
import re
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

VERSION = 2  # 1: numpy arrays pickled as numpy objects (refused: loading them runs pickle code)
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
                              f"version {VERSION}")
    return bundle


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
        return value.numpy()
    if isinstance(value, dict):
        return {k: to_numpy(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(to_numpy(v) for v in value)
    return value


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


def _plain(value: Any) -> Any:
    return list(map(_plain, value)) if isinstance(value, list | tuple) else value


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
