"""Atomic files: ``.npz`` checkpoints (arrays plus a JSON header naming the kind of object saved)
and JSON records.

Every file is written to a temporary file in the same folder, flushed to disk and renamed over
the target, so a crash leaves either the old file or the new one, never half of one.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np

from robotctl.errors import CheckpointError

_HEADER = "__header__"


def atomic_write(path: Path, write: Callable[[IO[bytes]], None]) -> None:
    """Create or replace ``path`` with what ``write`` writes to a binary file, atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as indented JSON to ``path``, atomically."""
    atomic_write(path, lambda f: f.write((json.dumps(data, indent=1) + "\n").encode()))


def save_npz(path: Path, kind: str, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
    """Write ``arrays`` and ``meta`` (JSON-serialisable) as a checkpoint of ``kind`` at ``path``."""
    header = np.frombuffer(json.dumps({"kind": kind, "meta": meta}).encode(), dtype=np.uint8)
    atomic_write(path, lambda f: np.savez(f, **{_HEADER: header}, **arrays))


def load_npz(path: Path, kind: str | None = None) -> tuple[str, dict[str, np.ndarray], dict]:
    """Read a checkpoint; returns ``(kind, arrays, meta)``. ``kind`` given: it must match."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        header = json.loads(arrays.pop(_HEADER).tobytes())
        found, meta = header["kind"], header["meta"]
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no such checkpoint") from None
    except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile) as e:
        raise CheckpointError(f"{path}: not a robotctl checkpoint or corrupt ({e})") from e
    if kind is not None and found != kind:
        raise CheckpointError(f"{path}: checkpoint holds a {found!r}, expected {kind!r}")
    return found, arrays, meta
