"""A resumable sweep of independent runs: every job's result kept as it arrives.

A sweep is a list of :class:`Job` (a module-level function, its keyword arguments, a unique
key) run on an executor (:mod:`robotctl.sweeps.executors`), with a progress bar over the jobs.
Given a state file (``OUT`` with ``.state.json``, :func:`state_path`), it holds the arguments
that determine the results and every finished job's result by key, replaced atomically after
each one. Started again with the same arguments, a sweep runs only the jobs not yet done; with
other arguments it is refused (``force`` starts over). The executor, its workers and the
scheduler are not arguments: a sweep begun locally may be resumed on Dask.

Every result goes through strict JSON (NaN becomes None) whether it was just computed or read
back, so a resumed sweep returns what an uninterrupted one does.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from robotctl.common.atomic_files import strict, write_json
from robotctl.common.progress import Progress
from robotctl.errors import ConfigError
from robotctl.sweeps.executors import Executor


@dataclass(frozen=True)
class Job:
    """One run: ``fn(**kwargs)``, known by ``key`` in its sweep (``fn`` module-level, the
    arguments picklable, the result JSON data)."""

    key: str
    fn: Callable[..., Any]
    kwargs: dict[str, Any] = field(default_factory=dict)


def call(job: Job) -> Any:
    """Run ``job`` (in a worker)."""
    return job.fn(**job.kwargs)


def state_path(out: Path) -> Path:
    """Where the sweep writing ``out`` keeps its state."""
    return Path(out).with_suffix(".state.json")


def read_state(path: Path, arguments: dict[str, Any], *, force: bool = False) -> dict | None:
    """The state saved at ``path`` by a sweep of the same ``arguments``; None if there is none
    (or ``force``).

    Raises:
        ConfigError: the file is unreadable or was written with other arguments.
    """
    path = Path(path)
    if force or not path.exists():
        return None
    try:
        saved = json.loads(path.read_text())
        before = saved["arguments"]
        if not isinstance(before, dict):
            raise TypeError(f"arguments: expected an object, got {type(before).__name__}")
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ConfigError(f"{path}: unreadable sweep state ({e}); --force starts over") from e
    now = strict(arguments)
    for key in sorted(set(now) | set(before)):
        if before.get(key) != now.get(key):
            raise ConfigError(f"{path}: a sweep with other arguments ({key} "
                              f"{before.get(key)!r} there, {now.get(key)!r} now); --force "
                              "starts over")
    return saved


def run_jobs(
    jobs: Sequence[Job],
    executor: Executor,
    *,
    state: Path | None = None,
    arguments: dict[str, Any] | None = None,
    force: bool = False,
    label: str = "runs",
    describe: Callable[[str, Any], str] | None = None,
    stream: TextIO | None = None,
) -> dict[str, Any]:
    """Every job's result by key, in the order of ``jobs`` (see the module docstring).

    Args:
        jobs: the runs; their keys must be unique.
        executor: where they run.
        state: the state file (None: nothing saved, nothing resumed).
        arguments: what determines the results (JSON data), checked against the state file's.
        force: ignore a saved state and start over.
        label: the progress bar's label.
        describe: ``describe(key, result)``, a few words shown beside the bar as each result
            arrives.
        stream: where the progress bar goes (default: stderr).
    """
    keys = [job.key for job in jobs]
    if len(set(keys)) != len(keys):
        raise ValueError("run_jobs: job keys must be unique")
    arguments = strict(arguments or {})
    saved = read_state(state, arguments, force=force) if state is not None else None
    results: dict[str, Any] = {k: v for k, v in (saved or {}).get("results", {}).items()
                               if k in keys}
    todo = [job for job in jobs if job.key not in results]
    progress = Progress(len(jobs), label, stream)
    if results:
        progress.update(len(results), f"{len(results)} from {state}")
    for index, result in executor.completed(call, todo):
        key = todo[index].key
        results[key] = json.loads(json.dumps(strict(result), allow_nan=False))
        if state is not None:
            write_json(state, {"arguments": arguments, "results": results})
        progress.update(len(results), describe(key, results[key]) if describe else key)
    return {key: results[key] for key in keys}
