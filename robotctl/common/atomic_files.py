"""Atomic files: ``.npz`` checkpoints (arrays plus a JSON header naming the kind of object saved)
and JSON records (strict JSON: NaN and infinities are written as ``null``).

Every file is written to a temporary file in the same folder, flushed to disk and renamed over
the target, so a crash leaves either the old file or the new one, never half of one.
"""

from __future__ import annotations

import json
import math
import os
import secrets
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np

from robotctl.errors import CheckpointError

_HEADER = "__header__"


def atomic_write(path: Path, write: Callable[[IO[bytes]], None]) -> None:
    """Create or replace ``path`` with what ``write`` writes to a binary file, atomically.

    The temporary file is created with mode 0o666 less the umask, like any new file, under a
    new random name (``O_EXCL | O_NOFOLLOW``), and renamed over ``path``: a symlink planted at
    ``path`` is replaced by the file, its target is never opened.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o666)
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    folder = os.open(path.parent, os.O_RDONLY)
    try:  # make the rename itself durable
        os.fsync(folder)
    finally:
        os.close(folder)


def strict(data: Any) -> Any:
    """``data`` with every non-finite float replaced by None (JSON has no NaN)."""
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, dict):
        return {k: strict(v) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [strict(v) for v in data]
    return data


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as indented strict JSON to ``path``, atomically (NaN becomes null)."""
    text = json.dumps(strict(data), indent=1, allow_nan=False) + "\n"
    atomic_write(path, lambda f: f.write(text.encode()))


def save_npz(
    path: Path,
    kind: str,
    arrays: dict[str, np.ndarray],
    meta: dict[str, Any],
    extra: dict[str, Any] | None = None,
) -> None:
    """Write ``arrays`` and ``meta`` (JSON-serialisable) as a checkpoint of ``kind`` at ``path``.

    ``extra`` is stored beside ``meta`` for the checkpoint's owner (e.g. a run's episode count);
    :func:`read_extra` gives it back.
    """
    header = json.dumps({"kind": kind, "meta": meta, "extra": extra or {}})
    data = np.frombuffer(header.encode(), dtype=np.uint8)
    atomic_write(path, lambda f: np.savez(f, **{_HEADER: data}, **arrays))


def _read(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    return arrays, json.loads(arrays.pop(_HEADER).tobytes())


def read_extra(path: Path) -> dict[str, Any]:
    """The ``extra`` a checkpoint was saved with (``{}`` if none); CheckpointError if corrupt."""
    path = Path(path)
    try:
        return dict(_read(path)[1].get("extra") or {})
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no such checkpoint") from None
    except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile) as e:
        raise CheckpointError(f"{path}: not a robotctl checkpoint or corrupt ({e})") from e


def load_npz(path: Path, kind: str | None = None) -> tuple[str, dict[str, np.ndarray], dict]:
    """Read a checkpoint; returns ``(kind, arrays, meta)``. ``kind`` given: it must match."""
    path = Path(path)
    try:
        arrays, header = _read(path)
        found, meta = header["kind"], header["meta"]
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no such checkpoint") from None
    except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile) as e:
        raise CheckpointError(f"{path}: not a robotctl checkpoint or corrupt ({e})") from e
    if kind is not None and found != kind:
        raise CheckpointError(f"{path}: checkpoint holds a {found!r}, expected {kind!r}")
    return found, arrays, meta
