"""Where many independent runs run: local processes or a Dask distributed cluster.

An executor has ``completed(fn, items)``, which yields ``(index, fn(items[index]))`` as each
result arrives, ``map(fn, items) -> list`` (results in the order of ``items``) and ``close()``;
``fn`` is a module-level function, ``items`` picklable. Every run draws its randomness from its
own seed alone and every worker runs one BLAS thread, so results do not depend on the executor,
the number of workers or which worker ran what.

- :class:`LocalExecutor`: a :class:`~concurrent.futures.ProcessPoolExecutor` of spawned workers
  (``workers=1`` runs in this process, no pool). Spawned, not forked: each worker imports numpy
  itself after :func:`robotctl.sweeps.threads.single_thread` has limited its threads.
- :class:`DaskExecutor`: ``distributed.Client(scheduler)`` for an existing cluster (its workers
  must have robotctl and the same numpy installed), or a ``LocalCluster`` of ``workers``
  single-threaded worker processes. Needs the ``cluster`` extra; Dask is imported only here.

Both are context managers; the pool, client and cluster are closed on every way out.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, Protocol

from robotctl.errors import ConfigError, MissingExtra, RobotctlError
from robotctl.sweeps.threads import single_thread

log = logging.getLogger(__name__)

EXECUTORS = ("local", "dask")


Done = Callable[[int], None] | None


class Executor(Protocol):
    def completed(self, fn: Callable[[Any], Any],
                  items: Iterable[Any]) -> Iterator[tuple[int, Any]]:
        """``(k, fn(items[k]))`` for every item, in the order the results arrive, computed
        wherever the executor runs things; work not yet done is cancelled if the caller stops
        early."""
        ...

    def map(self, fn: Callable[[Any], Any], items: Iterable[Any], done: Done = None) -> list[Any]:
        """``[fn(x) for x in items]``; ``done(k)`` is called in this process as the ``k``-th
        result (in any order) arrives."""
        ...

    def close(self) -> None: ...


class _Executor:
    """What both executors share: ``map`` over ``completed``, and the context manager."""

    def completed(self, fn: Callable[[Any], Any],
                  items: Iterable[Any]) -> Iterator[tuple[int, Any]]:
        raise NotImplementedError

    def map(self, fn: Callable[[Any], Any], items: Iterable[Any], done: Done = None) -> list[Any]:
        items = list(items)
        results: list[Any] = [None] * len(items)
        for k, (index, result) in enumerate(self.completed(fn, items), start=1):
            results[index] = result
            if done is not None:
                done(k)
        return results

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class LocalExecutor(_Executor):
    """``workers`` spawned processes on this machine (default: one per CPU)."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or os.cpu_count() or 1
        self._pool = None
        if self.workers > 1:
            self._pool = ProcessPoolExecutor(
                self.workers, mp_context=multiprocessing.get_context("spawn"),
                initializer=single_thread)

    def completed(self, fn: Callable[[Any], Any],
                  items: Iterable[Any]) -> Iterator[tuple[int, Any]]:
        if self._pool is None:
            for index, x in enumerate(items):
                yield index, fn(x)
            return
        futures = {self._pool.submit(fn, x): index for index, x in enumerate(items)}
        try:
            for future in as_completed(futures):
                yield futures[future], future.result()
        finally:
            for f in futures:
                f.cancel()

    def close(self, *, terminate: bool = False) -> None:
        """Shut the pool down, waiting for running tasks; ``terminate`` kills them instead."""
        if self._pool is None:
            return
        pool, self._pool = self._pool, None
        if terminate:
            # Ctrl-C or SIGTERM: do not wait for repeats whose results nobody will read.
            # Python 3.14 has terminate_workers(); before it, the pool's processes are private.
            kill = getattr(pool, "terminate_workers", None)
            if kill is not None:
                kill()
            else:
                for process in list(getattr(pool, "_processes", {}).values()):
                    process.terminate()
        pool.shutdown(wait=True, cancel_futures=True)

    def __exit__(self, kind: type | None, *exc: object) -> None:
        self.close(terminate=kind is not None and issubclass(kind, KeyboardInterrupt))

    def __repr__(self) -> str:
        return f"LocalExecutor(workers={self.workers}{', closed' if self._pool is None else ''})"


class DaskExecutor(_Executor):
    """Tasks on a Dask cluster: ``scheduler`` (an address such as ``tcp://host:8786``) or, when
    it is None, a ``LocalCluster`` of ``workers`` single-threaded processes."""

    def __init__(self, scheduler: str | None = None, workers: int | None = None) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError as e:
            raise MissingExtra(
                "--executor dask needs the 'cluster' extra: pip install -e '.[cluster]'") from e
        # Dask logs every worker and connection at INFO; keep robotctl's output to its own
        # lines unless the user asked for more (robotctl -v sets the root logger to DEBUG).
        if not log.isEnabledFor(logging.DEBUG):
            logging.getLogger("distributed").setLevel(logging.WARNING)
        self.scheduler, self.workers = scheduler, workers
        self._cluster = self._client = None
        try:
            if scheduler is None:
                self._cluster = LocalCluster(
                    n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                    processes=True, dashboard_address="127.0.0.1:0",  # any free port
                    silence_logs=logging.ERROR)
                self._client = Client(self._cluster)
            else:
                self._client = Client(scheduler, timeout="10s")
        except BaseException as e:
            self.close()
            if scheduler is not None and isinstance(e, OSError | TimeoutError):
                raise RobotctlError(f"--scheduler {scheduler}: cannot connect: {e}") from e
            raise

    def completed(self, fn: Callable[[Any], Any],
                  items: Iterable[Any]) -> Iterator[tuple[int, Any]]:
        from distributed import as_completed as dask_completed

        futures = self._client.map(fn, list(items), pure=False)
        index = {f.key: k for k, f in enumerate(futures)}
        try:
            for future, result in dask_completed(futures, with_results=True):
                yield index[future.key], result
        finally:
            self._client.cancel(futures)

    def close(self) -> None:
        for part in (self._client, self._cluster):
            if part is not None:
                try:
                    part.close()
                except Exception as e:  # closing must not hide the error that got us here
                    log.warning("closing %r: %s", part, e)
        self._client = self._cluster = None

    def __repr__(self) -> str:
        where = self.scheduler or f"LocalCluster({self.workers})"
        return f"DaskExecutor({where}{', closed' if self._client is None else ''})"


def open_executor(kind: str, *, scheduler: str | None = None,
                  workers: int | None = None) -> LocalExecutor | DaskExecutor:
    """The executor ``kind`` (one of :data:`EXECUTORS`) names, with ``workers`` processes
    (None: one per CPU) or on the Dask ``scheduler``."""
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers: expected an integer >= 1, got {workers}")
    if kind == "local":
        if scheduler is not None:
            raise ConfigError("--scheduler: only with --executor dask")
        return LocalExecutor(workers)
    if kind == "dask":
        return DaskExecutor(scheduler, workers)
    raise ConfigError(f"--executor: unknown {kind!r}, expected one of {', '.join(EXECUTORS)}")
