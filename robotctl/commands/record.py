"""``robotctl record``: transitions under a fully random policy, for the offline parameter test.

An ordinary run (:func:`robotctl.runs.build.build` with the ``random`` learner, which acts uniformly
at random and learns nothing) into an ordinary run directory: ``run.db`` with the configuration,
versions, seed and every experience, ``summary.json``. It stops after ``--samples`` experiences,
in the middle of an episode if need be: that last episode's experiences are kept in ``run.db``
(every one of them is a whole transition) but it has no episode row, as in a run stopped by a
signal. The store is WAL SQLite and committed every half second, so a recording killed (even by
SIGKILL) keeps what was committed and ``robotctl evaluate`` reads it.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
from pathlib import Path

from robotctl.common.progress import Progress
from robotctl.errors import ConfigError
from robotctl.loop.controller import StepRecord
from robotctl.runs.build import build
from robotctl.runs.config import load_config
from robotctl.tasks import TASKS

HELP = (
    "record transitions under a fully random policy (the offline parameter test's data) into "
    "a run directory, on the simulator or a robot"
)
EXAMPLE = "robotctl record --task centre --samples 2000 --seed 0 --out runs/random2000"


class _Enough(Exception):
    """Raised by the step hook once ``--samples`` experiences are recorded."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--task", choices=TASKS, default=None, help="task (default centre)")
    p.add_argument("--driver", default=None, metavar="URL",
                   help="robot link (thymio+dbus://session/thymio-II, ...); default the "
                   "config's [run] driver, else the simulator sim://<task>?seed=<seed>")
    p.add_argument("--samples", type=int, required=True, metavar="N",
                   help="experiences to record (the seed recorded 2000)")
    p.add_argument("--seed", type=int, default=None,
                   help="seed of the random actions, the starts and the simulator (default 0)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="run directory")
    p.add_argument("--config", type=Path, default=None,
                   help="TOML run configuration (a robot needs [run] camera and classifier)")
    p.add_argument("--force", action="store_true", help="replace the run already in --out")


def run(args: argparse.Namespace) -> int:
    if args.samples < 1:
        raise ConfigError(f"--samples: expected an integer >= 1, got {args.samples}")
    config = load_config(args.config)
    flags = {k: v for k in ("task", "seed", "driver") if (v := getattr(args, k)) is not None}
    try:
        # every episode has at least one step, so --samples episodes always suffice
        spec = dataclasses.replace(config.run, learner="random", episodes=args.samples, **flags)
    except ConfigError as e:
        raise ConfigError(f"--{e}") from None
    config = dataclasses.replace(config, run=spec)
    source = str(args.config) if args.config else "defaults"
    progress = Progress(args.samples, "  record")
    count = 0

    def stop_at_samples(record: StepRecord) -> None:
        nonlocal count
        count += 1
        if count % 100 == 0 or count == args.samples:
            progress.update(count, f"episode {record.episode}")
        if count >= args.samples:
            raise _Enough

    with build(config, out=args.out, force=args.force, source=source) as r:
        r.controller.hooks.append(stop_at_samples)  # after the store's recorder
        with contextlib.suppress(_Enough):
            r.execute()
        counts = r.store.counts()
    cut = ", the last one cut at --samples" if count >= args.samples else ""
    print(f"recorded {counts['experiences']} experiences ({counts['episodes']} finished "
          f"episodes{cut}) into {args.out}/run.db")
    return 0
