"""A run directory ``DIR``: ``run.db`` (:mod:`robotctl.runs.store`), ``summary.json``,
``checkpoint.npz``, ``timing.json`` and plots. :class:`RunDirectory` checks it before a run starts
and keeps one writer at a time (an ``flock`` on ``DIR/.lock``)."""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import logging
import os
import sqlite3
import tempfile
from datetime import UTC, datetime
from pathlib import Path

from robotctl.errors import ConfigError
from robotctl.runs.store import connect

log = logging.getLogger(__name__)

_RUN_FILES = (
    "run.db", "run.db-wal", "run.db-shm", "run.db-journal",
    "summary.json", "checkpoint.npz", "checkpoint.prev.npz", "timing.json",
)  # fmt: skip
_RUN_MARKERS = ("run.db", "summary.json", "checkpoint.npz")


class RunDirectory:
    """A run directory DIR: run.db, summary.json, checkpoint.npz, plots; one writer at a time.

    Every check happens in the constructor, before any work starts; each failure is a one-line
    :class:`ConfigError` naming the path. The lock on ``DIR/.lock`` is held until :meth:`close`
    (or the death of the process).

    Args:
        path: the directory; missing parents are created.
        resume: continue the run in it (``run.db`` must exist).
        force: delete the previous run's files (never unknown files or sub-folders).
    """

    def __init__(self, path: Path, *, resume: bool = False, force: bool = False) -> None:
        self.path = Path(path)
        self.resume = resume
        self.db_path = self.path / "run.db"
        self._lock_fd: int | None = None
        if resume and force:
            raise ConfigError(f"{self.path}: --resume and --force exclude each other; pick one")
        if self.path.exists() and not self.path.is_dir():
            raise ConfigError(f"{self.path} is a file, not a run directory; choose another --out")
        if resume and not self.db_path.is_file():
            raise ConfigError(
                f"nothing to resume in {self.path} (no run.db); drop --resume to start a new run"
            )
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise ConfigError(
                f"cannot create run directory {self.path}: {e.strerror}; choose another --out"
            ) from e
        self._check_writable()
        self._lock()
        try:
            if not resume and any((self.path / name).exists() for name in _RUN_MARKERS):
                if not force:
                    raise ConfigError(
                        f"{self.path} holds a run ({_describe_run(self.path)}); "
                        "use --resume to continue it or --force to replace it"
                    )
                self._remove_run_files()
        except BaseException:
            self.close()
            raise

    def _check_writable(self) -> None:
        hint = "choose another --out or fix its permissions"
        if not os.access(self.path, os.W_OK | os.X_OK):
            raise ConfigError(f"{self.path} is not writable; {hint}")
        # os.access trusts permission bits (and root passes them all); only a write tells the truth.
        try:
            fd, probe = tempfile.mkstemp(prefix=".probe.", dir=self.path)
            os.close(fd)
            os.unlink(probe)
        except OSError as e:
            raise ConfigError(f"{self.path} is not writable ({e.strerror}); {hint}") from e

    def _lock(self) -> None:
        lock_path = self.path / ".lock"
        try:
            fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o666)  # the umask decides
        except OSError as e:
            raise ConfigError(f"cannot open {lock_path}: {e.strerror}; fix its permissions") from e
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            pid = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            if e.errno not in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise ConfigError(f"cannot lock {lock_path}: {e.strerror}") from e
            if pid == str(os.getpid()):
                raise ConfigError(f"{self.path} is already open in this process") from None
            raise ConfigError(
                f"{self.path} is in use by another robotctl process (pid {pid}); "
                "wait for it to finish or choose another --out"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._lock_fd = fd

    def _remove_run_files(self) -> None:
        doomed = [self.path / name for name in _RUN_FILES] + sorted(self.path.glob("*.png"))
        for p in doomed:
            if p.is_symlink() or p.is_file():
                try:
                    p.unlink()
                except FileNotFoundError:
                    pass
                except OSError as e:
                    raise ConfigError(
                        f"cannot remove {p} for --force: {e.strerror}; remove it by hand"
                    ) from e
                log.info("--force: removed %s", p)

    @property
    def closed(self) -> bool:
        return self._lock_fd is None

    def close(self) -> None:
        """Release the lock; idempotent."""
        fd, self._lock_fd = self._lock_fd, None
        if fd is not None:
            os.close(fd)  # closing the last descriptor releases the flock

    def __enter__(self) -> RunDirectory:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self.closed else "locked"
        return f"RunDirectory({str(self.path)!r}, resume={self.resume}, {state})"


def _describe_run(path: Path) -> str:
    """'started <time>, <n> episodes' for the run in ``path``, as far as can be told."""
    db = path / "run.db"
    if db.exists():
        try:
            with contextlib.closing(connect(db, readonly=True)) as conn:
                (started,) = conn.execute("SELECT started FROM runs").fetchone()
                (n,) = conn.execute("SELECT count(*) FROM episodes").fetchone()
            return f"started {started}, {n} episode{'' if n == 1 else 's'}"
        except (sqlite3.Error, TypeError) as e:
            return f"run.db unreadable: {e}"
    summary = path / "summary.json"
    try:
        n = len(json.loads(summary.read_text())["episodes"])
        when = datetime.fromtimestamp(summary.stat().st_mtime, UTC)
        return f"summary.json of {when.isoformat(timespec='seconds')}, {n} episodes"
    except (OSError, ValueError, KeyError, TypeError):
        return "no run.db; summary.json or checkpoint.npz"
