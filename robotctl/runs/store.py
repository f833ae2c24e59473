"""A run's SQLite store, ``run.db``: the run, its episodes, every experience.

:class:`RunStore` reads and writes ``run.db``; the directory around it is
:class:`~robotctl.runs.directory.RunDirectory`'s.

Schema of ``run.db`` (``PRAGMA application_id`` = 0x52424354 "RBCT", ``PRAGMA user_version`` =
:data:`SCHEMA_VERSION`; both are checked on open)::

    runs          one row
      id          INTEGER PRIMARY KEY  always 1
      schema      INTEGER  NOT NULL    SCHEMA_VERSION the run was written with
      started     TEXT     NOT NULL    start time, ISO 8601 UTC ("2026-05-09T07:35:25+00:00")
      seed        INTEGER  NOT NULL
      config      TEXT     NOT NULL    JSON object
      versions    TEXT     NOT NULL    JSON object, package -> version
    episodes      one row per finished episode
      idx         INTEGER PRIMARY KEY  0-based episode index (the row's "index")
      data        TEXT     NOT NULL    JSON object: the whole row as given, "index" included
    experiences   one row per control step; PRIMARY KEY (episode, step), WITHOUT ROWID
      episode     INTEGER  NOT NULL    0-based episode index
      step        INTEGER  NOT NULL    step within the episode
      state       BLOB     NOT NULL    float64 little-endian; length = bytes / 8
      action      BLOB     NOT NULL    same encoding
      reward      REAL                 NULL stands for NaN (SQLite stores NaN as NULL)
      next_state  BLOB     NOT NULL    same encoding
      done        INTEGER  NOT NULL    0 or 1
      time_s      REAL                 time of the step on the run's clock, s; NULL = NaN
      learned     INTEGER  NOT NULL    1 if the learner took the experience, 0 if dropped
    interventions one row per supervisor act; PRIMARY KEY (episode, step, kind), WITHOUT ROWID;
                  made by the first one (a store without any has no such table)
      episode     INTEGER  NOT NULL    0-based episode index
      step        INTEGER  NOT NULL    step within the episode (the experience it acted on)
      kind        TEXT     NOT NULL    "supervisor": the supervisor table chose the executed
                                       action; "person": a person did (teleop); "veto": a
                                       person vetoed ``action``, the robot stopped instead;
                                       "reward": a person added ``value`` to the step's reward
                                       (the experience's reward includes it)
      action      BLOB     NOT NULL    the action chosen or vetoed (float64, like experiences)
      value       REAL                 the added reward ("reward" rows), else NULL

Vectors are raw float64 bytes rather than JSON: about ten times cheaper to encode on the control
thread, exact, and NaN/inf survive. Episode metrics are JSON (Python's dialect, so NaN survives).
"""

from __future__ import annotations

import contextlib
import json
import logging
import numbers
import os
import queue
import sqlite3
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from robotctl.errors import StoreError

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1

_APPLICATION_ID = 0x52424354  # "RBCT"
_F64 = np.dtype("<f8")
_BATCH_S = 0.5  # longest a queued row waits before its transaction starts, s
_TIMEOUT_S = 60.0  # longest flush/truncate/close wait for the writer thread, s
_BUSY_MS = 10_000  # how long a connection waits for another one's write lock, ms
_SCHEMA = """
CREATE TABLE runs (
    id INTEGER PRIMARY KEY CHECK (id = 1),
    schema INTEGER NOT NULL,
    started TEXT NOT NULL,
    seed INTEGER NOT NULL,
    config TEXT NOT NULL,
    versions TEXT NOT NULL
);
CREATE TABLE episodes (
    idx INTEGER PRIMARY KEY,
    data TEXT NOT NULL
);
CREATE TABLE experiences (
    episode INTEGER NOT NULL,
    step INTEGER NOT NULL,
    state BLOB NOT NULL,
    action BLOB NOT NULL,
    reward REAL,
    next_state BLOB NOT NULL,
    done INTEGER NOT NULL,
    time_s REAL,
    learned INTEGER NOT NULL,
    PRIMARY KEY (episode, step)
) WITHOUT ROWID;
"""
_INTERVENTIONS = """
CREATE TABLE IF NOT EXISTS interventions (
    episode INTEGER NOT NULL,
    step INTEGER NOT NULL,
    kind TEXT NOT NULL,
    action BLOB NOT NULL,
    value REAL,
    PRIMARY KEY (episode, step, kind)
) WITHOUT ROWID
"""
INTERVENTION_KINDS = ("supervisor", "person", "veto", "reward")
_INSERT_EXPERIENCE = "INSERT INTO experiences VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)"
_INSERT_INTERVENTION = "INSERT INTO interventions VALUES (?, ?, ?, ?, ?)"
_INSERT_EPISODE = "INSERT INTO episodes (idx, data) VALUES (?, ?)"


def connect(path: Path, *, readonly: bool = False) -> sqlite3.Connection:
    """A connection to an existing ``run.db`` in autocommit mode (transactions are explicit)."""
    uri = path.resolve().as_uri() + ("?mode=ro" if readonly else "?mode=rw")
    conn = sqlite3.connect(
        uri, uri=True, isolation_level=None, check_same_thread=False, timeout=_BUSY_MS / 1000
    )
    # WAL + synchronous=NORMAL: a commit is not fsynced (only checkpoints are), so power loss
    # can lose the last transactions but never corrupts the file; an application crash loses
    # nothing committed. The store's own flush() is the durability point the caller relies on.
    if not readonly:
        conn.execute("PRAGMA journal_mode=WAL")
    conn.execute("PRAGMA synchronous=NORMAL")
    # The store only appends and reads back whole tables: a small page cache does, and keeps a
    # daemon's resident memory flat over hours (SQLite's default is 2 MiB per connection).
    conn.execute("PRAGMA cache_size=-256")
    return conn


def _f64(x: ArrayLike, name: str) -> bytes:
    a = np.asarray(x, dtype=_F64)
    if a.ndim != 1:
        raise StoreError(f"{name} must be a 1-D array, got shape {a.shape}")
    return a.tobytes()


@dataclass(slots=True)
class _Job:
    """A request to the writer: commit everything before it, then run ``fn`` in a transaction."""

    fn: Callable[[sqlite3.Connection], None] | None = None
    done: threading.Event = field(default_factory=threading.Event)
    error: BaseException | None = None


@dataclass(slots=True)
class _Episode:
    index: int
    data: str


@dataclass(slots=True)
class _Intervention:
    row: tuple


_STOP = object()


class RunStore:
    """SQLite (WAL) store of one run: the run row, its episodes, every experience.

    Writes (``add_experience``, ``add_episode``) are queued and committed by a writer thread
    with its own connection, one transaction every 0.5 s at most; ``flush`` waits for them.
    Reads go through a second connection and see committed rows only. Build with
    :meth:`create` or :meth:`open`; close with :meth:`close` (queued rows are lost otherwise).
    """

    def __init__(self, path: Path) -> None:
        """Use :meth:`create` or :meth:`open`."""
        self.path = Path(path)
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._error: BaseException | None = None
        self._closed = False
        self._ready = threading.Event()
        self._wake = threading.Event()  # a job or stop is queued: commit now
        self._read_lock = threading.Lock()
        self._reader: sqlite3.Connection | None = None
        self._thread = threading.Thread(target=self._run, name="run-store", daemon=True)

    # -- construction -----------------------------------------------------------------------

    @classmethod
    def create(cls, path: Path, *, config: dict, seed: int, versions: dict[str, str]) -> RunStore:
        """Create a new ``run.db`` at ``path`` (refused if it exists) holding the run row."""
        path = Path(path)
        try:
            row = (
                SCHEMA_VERSION,
                datetime.now(UTC).isoformat(timespec="seconds"),
                int(seed),
                json.dumps(config),
                json.dumps(versions),
            )
        except (TypeError, ValueError) as e:
            raise StoreError(f"{path}: config or versions not JSON-serialisable: {e}") from e
        try:
            os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        except FileExistsError:
            raise StoreError(f"{path} already exists; open it with RunStore.open") from None
        except OSError as e:
            raise StoreError(f"cannot create {path}: {e.strerror}") from e
        try:
            with contextlib.closing(connect(path)) as conn:
                conn.execute("BEGIN IMMEDIATE")
                for statement in _SCHEMA.split(";"):
                    if statement.strip():
                        conn.execute(statement)
                conn.execute(f"PRAGMA application_id={_APPLICATION_ID}")
                conn.execute(f"PRAGMA user_version={SCHEMA_VERSION}")
                conn.execute("INSERT INTO runs VALUES (1, ?, ?, ?, ?, ?)", row)
                conn.execute("COMMIT")
        except sqlite3.Error as e:
            raise StoreError(f"cannot create {path}: {e}") from e
        return cls._start(path)

    @classmethod
    def open(cls, path: Path) -> RunStore:
        """Open an existing ``run.db``, to continue it (resume) or to read it."""
        path = Path(path)
        if not path.is_file():
            raise StoreError(f"{path}: no such run store")
        try:
            with contextlib.closing(connect(path)) as conn:
                (app,) = conn.execute("PRAGMA application_id").fetchone()
                (version,) = conn.execute("PRAGMA user_version").fetchone()
        except sqlite3.Error as e:
            raise StoreError(f"{path}: not a robotctl run store ({e})") from e
        if app != _APPLICATION_ID:
            raise StoreError(f"{path}: not a robotctl run store (application_id {app:#x})")
        if version != SCHEMA_VERSION:
            raise StoreError(
                f"{path}: run store of schema {version}, this robotctl reads schema "
                f"{SCHEMA_VERSION}; use a matching robotctl version"
            )
        return cls._start(path)

    @classmethod
    def _start(cls, path: Path) -> RunStore:
        store = cls(path)
        store._thread.start()
        if not store._ready.wait(_TIMEOUT_S):
            raise StoreError(f"{path}: writer thread did not start within {_TIMEOUT_S} s")
        try:
            store._raise_if_failed()
            store._reader = connect(path)
            store._reader.execute("PRAGMA query_only=ON")
        except BaseException:
            with contextlib.suppress(StoreError):
                store.close()
            raise
        return store

    # -- writing (any thread; never blocks) ---------------------------------------------------

    def add_experience(
        self,
        *,
        episode: int,
        step: int,
        state: ArrayLike,
        action: ArrayLike,
        reward: float,
        next_state: ArrayLike,
        done: bool,
        time_s: float,
        learned: bool,
    ) -> None:
        """Queue one experience (vectors copied now) and return at once; see :meth:`flush`.

        ``time_s`` is the step's time on the run's clock, s. Raises StoreError if the writer
        has already failed or a vector is not 1-D.
        """
        if self._closed or self._error is not None:
            self._raise_if_unusable()
        self._queue.put((
            int(episode), int(step), _f64(state, "state"), _f64(action, "action"),
            float(reward), _f64(next_state, "next_state"), int(bool(done)), float(time_s),
            int(bool(learned)),
        ))  # fmt: skip

    def add_intervention(self, *, episode: int, step: int, kind: str, action: ArrayLike,
                         value: float | None = None) -> None:
        """Queue one supervisor act on experience (episode, step): ``kind`` one of
        :data:`INTERVENTION_KINDS` (see the schema), ``value`` the added reward of "reward"."""
        if self._closed or self._error is not None:
            self._raise_if_unusable()
        if kind not in INTERVENTION_KINDS:
            raise StoreError(f"{self.path}: intervention kind {kind!r}, expected one of "
                             f"{', '.join(INTERVENTION_KINDS)}")
        self._queue.put(_Intervention((int(episode), int(step), kind, _f64(action, "action"),
                                       None if value is None else float(value))))

    def add_episode(self, row: dict) -> None:
        """Queue one episode row: ``row["index"]`` (int, 0-based) plus JSON-able metrics."""
        if self._closed or self._error is not None:
            self._raise_if_unusable()
        index = row.get("index")
        if not isinstance(index, numbers.Integral) or isinstance(index, bool) or index < 0:
            raise StoreError(f"{self.path}: episode row needs an int 'index' >= 0, got {index!r}")
        try:
            data = json.dumps(row, default=_json_default)
        except (TypeError, ValueError) as e:
            raise StoreError(f"{self.path}: episode {index} not JSON-serialisable: {e}") from e
        self._queue.put(_Episode(int(index), data))

    def flush(self) -> None:
        """Block until everything queued so far is committed (at most 60 s).

        Raises StoreError, with the cause chained, if the writer thread failed (disk full...).
        """
        self._raise_if_unusable()
        self._call(_Job(), "flush")

    def truncate(self, episodes: int) -> None:
        """Delete the episodes ``>= episodes`` and their experiences, once queued rows are in."""
        self._raise_if_unusable()
        if not isinstance(episodes, numbers.Integral) or episodes < 0:
            raise StoreError(f"{self.path}: truncate needs an int >= 0, got {episodes!r}")
        n = int(episodes)

        def delete(conn: sqlite3.Connection) -> None:
            conn.execute("DELETE FROM experiences WHERE episode >= ?", (n,))
            conn.execute("DELETE FROM episodes WHERE idx >= ?", (n,))
            if _has_interventions(conn):
                conn.execute("DELETE FROM interventions WHERE episode >= ?", (n,))

        self._call(_Job(delete), "truncate")

    def _call(self, job: _Job, what: str) -> None:
        self._queue.put(job)
        self._wake.set()
        deadline = time.monotonic() + _TIMEOUT_S
        while not job.done.wait(min(0.1, max(0.0, deadline - time.monotonic()))):
            self._raise_if_failed()
            if time.monotonic() >= deadline:
                raise StoreError(f"{self.path}: {what} not done within {_TIMEOUT_S} s")
        self._raise_if_failed()
        if job.error is not None:
            raise StoreError(f"{self.path}: {what} failed: {job.error}") from job.error

    # -- reading (committed rows only) --------------------------------------------------------

    def _query(self, sql: str, args: tuple = ()) -> list[tuple]:
        if self._closed or self._reader is None:
            raise StoreError(f"{self.path}: store is closed")
        try:
            with self._read_lock:
                return self._reader.execute(sql, args).fetchall()
        except sqlite3.Error as e:
            raise StoreError(f"{self.path}: read failed: {e}") from e

    def run_info(self) -> dict:
        """``{"config", "versions", "seed", "started", "schema"}`` of the run row."""
        rows = self._query("SELECT config, versions, seed, started, schema FROM runs")
        if not rows:
            raise StoreError(f"{self.path}: no run row; the store is damaged")
        config, versions, seed, started, schema = rows[0]
        return {
            "config": json.loads(config),
            "versions": json.loads(versions),
            "seed": seed,
            "started": started,
            "schema": schema,
        }

    def episodes(self) -> list[dict]:
        """Committed episode rows in index order, as given to :meth:`add_episode`."""
        return [json.loads(d) for (d,) in self._query("SELECT data FROM episodes ORDER BY idx")]

    def experiences(self, episode: int | None = None) -> dict[str, np.ndarray]:
        """Committed experiences (all, or one episode's) as columns, ordered by (episode, step).

        ``state``, ``action`` and ``next_state`` are (N, d) float64 (d = 0 when N = 0); ``done``
        and ``learned`` bool; ``episode`` and ``step`` int64; ``reward`` and ``time_s`` (s)
        float64. Raises StoreError if the selected rows' vectors differ in length.
        """
        sql = "SELECT * FROM experiences"
        args: tuple = ()
        if episode is not None:
            sql, args = sql + " WHERE episode = ?", (int(episode),)
        rows = self._query(sql + " ORDER BY episode, step", args)
        cols = list(zip(*rows, strict=True)) if rows else [()] * 9
        ep, step, state, action, reward, next_state, done, time_s, learned = cols
        return {
            "episode": np.array(ep, dtype=np.int64),
            "step": np.array(step, dtype=np.int64),
            "state": self._matrix(state, "state"),
            "action": self._matrix(action, "action"),
            "reward": np.array(reward, dtype=np.float64),  # NULL (NaN) -> nan
            "next_state": self._matrix(next_state, "next_state"),
            "done": np.array(done, dtype=bool),
            "time_s": np.array(time_s, dtype=np.float64),
            "learned": np.array(learned, dtype=bool),
        }

    def interventions(self) -> list[dict]:
        """Committed supervisor acts ordered by (episode, step, kind): dicts with ``episode``,
        ``step``, ``kind``, ``action`` (float64 array) and ``value`` (None unless "reward")."""
        if not self._query("SELECT 1 FROM sqlite_master WHERE name = 'interventions'"):
            return []
        rows = self._query("SELECT * FROM interventions ORDER BY episode, step, kind")
        return [{"episode": e, "step": st, "kind": k, "action": np.frombuffer(a, dtype=_F64).copy(),
                 "value": v} for e, st, k, a, v in rows]

    def _matrix(self, blobs: tuple[bytes, ...], name: str) -> np.ndarray:
        sizes = {len(b) for b in blobs}
        if len(sizes) > 1:
            dims = sorted(s // _F64.itemsize for s in sizes)
            raise StoreError(f"{self.path}: {name} vectors of lengths {dims}; read one episode")
        width = sizes.pop() // _F64.itemsize if sizes else 0
        flat = np.frombuffer(b"".join(blobs), dtype=_F64)
        return flat.reshape(len(blobs), width).astype(np.float64)

    def counts(self) -> dict[str, int]:
        """Committed rows: ``{"episodes", "experiences", "learned", "dropped"}``."""
        ((episodes, experiences, learned),) = self._query(
            "SELECT (SELECT count(*) FROM episodes), count(*), coalesce(sum(learned), 0) "
            "FROM experiences"
        )
        return {
            "episodes": episodes,
            "experiences": experiences,
            "learned": learned,
            "dropped": experiences - learned,
        }

    # -- lifetime -----------------------------------------------------------------------------

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Commit what is queued, stop the writer thread, close; idempotent.

        Raises StoreError if the writer failed (queued rows were lost) or did not stop in 60 s.
        """
        if self._closed:
            return
        self._closed = True
        # The read-only connection goes first: the writer's connection, closing last, folds the
        # WAL back into run.db and removes run.db-wal and run.db-shm.
        with self._read_lock:
            if self._reader is not None:
                self._reader.close()
                self._reader = None
        if self._thread.is_alive():
            self._queue.put(_STOP)
            self._wake.set()
            self._thread.join(_TIMEOUT_S)
            if self._thread.is_alive():
                raise StoreError(f"{self.path}: writer did not stop within {_TIMEOUT_S} s")
        self._raise_if_failed()

    def __enter__(self) -> RunStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else "failed" if self._error else "open"
        return f"RunStore({str(self.path)!r}, {state})"

    def _raise_if_failed(self) -> None:
        if self._error is not None:
            raise StoreError(
                f"{self.path}: writing the run store failed: {self._error}"
            ) from self._error

    def _raise_if_unusable(self) -> None:
        self._raise_if_failed()
        if self._closed:
            raise StoreError(f"{self.path}: store is closed")

    # -- the writer thread --------------------------------------------------------------------

    def _run(self) -> None:
        try:
            conn = connect(self.path)
        except BaseException as e:  # reported by _start
            self._error = e
            self._ready.set()
            return
        self._ready.set()
        try:
            while self._write_batch(conn):
                pass
        except BaseException as e:  # handed to the callers by flush()/close()/add_*()
            # only with -v: the caller's one-line StoreError is what the user reads first
            log.debug("run store writer failed on %s", self.path, exc_info=True)
            self._error = e
            self._release_waiters()
        finally:
            conn.close()

    def _write_batch(self, conn: sqlite3.Connection) -> bool:
        """Collect one batch, commit it, run the job that ended it; False once stopped.

        The writer wakes once per batch, not once per row: after the first row it waits up to
        ``_BATCH_S`` (a flush, truncate or close wakes it at once), then takes everything queued.
        """
        try:
            item = self._queue.get(timeout=1.0)
        except queue.Empty:
            return True
        if item is not _STOP and not isinstance(item, _Job):
            self._wake.wait(_BATCH_S)
            self._wake.clear()
        rows: list[tuple] = []
        episodes: list[tuple[int, str]] = []
        acts: list[tuple] = []
        while True:
            if type(item) is tuple:
                rows.append(item)
            elif isinstance(item, _Episode):
                episodes.append((item.index, item.data))
            elif isinstance(item, _Intervention):
                acts.append(item.row)
            else:
                break  # a _Job or _STOP: commit first, then act on it
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                item = None
                break
        if rows or episodes or acts:
            conn.execute("BEGIN IMMEDIATE")
            try:
                conn.executemany(_INSERT_EXPERIENCE, rows)
                conn.executemany(_INSERT_EPISODE, episodes)
                if acts:
                    conn.execute(_INTERVENTIONS)
                    conn.executemany(_INSERT_INTERVENTION, acts)
                conn.execute("COMMIT")
            except BaseException:
                _rollback(conn)
                raise
        if item is _STOP:
            return False
        if isinstance(item, _Job):
            self._run_job(conn, item)
        return True

    @staticmethod
    def _run_job(conn: sqlite3.Connection, job: _Job) -> None:
        try:
            if job.fn is not None:
                conn.execute("BEGIN IMMEDIATE")
                try:
                    job.fn(conn)
                    conn.execute("COMMIT")
                except BaseException:
                    _rollback(conn)
                    raise
        except Exception as e:  # the job's own failure goes to its caller only
            job.error = e
        finally:
            job.done.set()

    def _release_waiters(self) -> None:
        """After a failure: drop what is queued and wake every waiting flush/truncate."""
        with contextlib.suppress(queue.Empty):
            while True:
                item = self._queue.get_nowait()
                if isinstance(item, _Job):
                    item.done.set()


def _has_interventions(conn: sqlite3.Connection) -> bool:
    return bool(conn.execute(
        "SELECT 1 FROM sqlite_master WHERE name = 'interventions'").fetchall())


def _rollback(conn: sqlite3.Connection) -> None:
    """Roll back if a transaction is still open (SQLite ends some failed ones itself)."""
    if conn.in_transaction:
        with contextlib.suppress(sqlite3.Error):
            conn.execute("ROLLBACK")


def _json_default(x: Any) -> Any:
    """numpy scalars and arrays in episode rows become plain numbers and lists."""
    if isinstance(x, np.generic | np.ndarray):
        return x.tolist()
    raise TypeError(f"{type(x).__name__} is not JSON-serialisable")
