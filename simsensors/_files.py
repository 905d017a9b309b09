"""File helpers shared by the dataset writer and the study applications: atomic writes and the one JSON encoder
hook for NumPy values. Standard library and NumPy only (every layer may use it)."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

__all__ = ["atomic_write_bytes", "atomic_write_text", "json_default"]


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename, so a reader never
    sees half a file; a failed write leaves no temporary file behind."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write_text(path: Path, text: str) -> None:
    """:func:`atomic_write_bytes` of UTF-8 text."""
    atomic_write_bytes(path, text.encode("utf-8"))


def json_default(o):
    """``json.dumps(..., default=json_default)``: NumPy arrays as lists, NumPy scalars as Python numbers, paths
    as strings; anything else is a ``TypeError`` (a value nobody meant to write is a bug, not a string)."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, os.PathLike):
        return os.fspath(o)
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")
