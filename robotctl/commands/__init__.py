"""One module per ``robotctl`` subcommand; see :mod:`robotctl.cli` for what each provides.

Shared here: :func:`check_out`, how every command checks a file it is asked to write, and
:func:`add_executor_arguments`, :func:`check_executor_arguments` and
:func:`open_executor_of`, the options of every command that
runs many independent runs (``tune``, ``experiment``).
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Iterable
from pathlib import Path

from robotctl.errors import ConfigError
from robotctl.sweeps.executors import EXECUTORS, DaskExecutor, LocalExecutor, open_executor


def _same_file(a: Path, b: Path) -> bool:
    try:
        if a.resolve() == b.resolve():
            return True
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def check_out(out: Path, inputs: Iterable[Path], option: str = "--out") -> None:
    """Refuse an output file that is one of ``inputs``, a folder, or in a folder that is missing.

    A missing folder is refused, not created: it is more often a typo than a wish.

    Raises:
        ConfigError: the message names ``option``, the file and the folder or input.
    """
    folder = out.parent
    if not folder.is_dir():
        what = "is not a folder" if folder.exists() else "does not exist (create it first)"
        raise ConfigError(f"{option} {out}: folder {folder} {what}")
    if out.is_dir():
        raise ConfigError(f"{option} {out}: is a folder; give a file name")
    for path in inputs:
        if _same_file(out, path):
            raise ConfigError(f"{option} {out}: is the input {path}; writing would overwrite it")


def add_executor_arguments(p: argparse.ArgumentParser, what: str = "runs") -> None:
    """``--executor``, ``--scheduler`` and ``--workers``: where ``what`` run."""
    p.add_argument("--executor", choices=EXECUTORS, default="local",
                   help=f"where the {what} run: local processes (default) or a Dask "
                   "distributed cluster")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask scheduler, e.g. tcp://10.0.0.5:8786 (default: a LocalCluster "
                   "of --workers)")
    p.add_argument("--workers", type=int, default=None, metavar="K",
                   help="worker processes (local, or the LocalCluster's); default one per CPU")


def check_executor_arguments(args: argparse.Namespace) -> None:
    """Refuse a nonsense combination of :func:`add_executor_arguments`' options before any work
    starts (ConfigError)."""
    if args.scheduler is not None and args.executor != "dask":
        raise ConfigError("--scheduler: only with --executor dask")
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers: expected an integer >= 1, got {args.workers}")


def open_executor_of(args: argparse.Namespace) -> LocalExecutor | DaskExecutor:
    """The executor the options of :func:`add_executor_arguments` name (MissingExtra without
    Dask)."""
    check_executor_arguments(args)
    return open_executor(args.executor, scheduler=args.scheduler, workers=args.workers)
