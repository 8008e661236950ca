"""Checkpoints: one versioned bundle per run folder, written atomically."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

VERSION = 1
FILENAME = "checkpoint.pt"


def save(path: str | Path, bundle: dict[str, Any]) -> Path:
    """Write {'version', **bundle} to `path` (a file, or a folder holding checkpoint.pt)."""
    path = Path(path)
    if path.is_dir():
        path = path / FILENAME
    tmp = path.with_suffix(".tmp")
    torch.save({"version": VERSION, **bundle}, tmp)
    os.replace(tmp, path)  # a crash mid-write leaves the previous checkpoint intact
    return path


def load(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if path.is_dir():
        path = path / FILENAME
    bundle = torch.load(path, map_location="cpu", weights_only=False)
    if bundle.get("version") != VERSION:
        raise ValueError(f"{path}: checkpoint version {bundle.get('version')} != {VERSION}")
    return bundle
