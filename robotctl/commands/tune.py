"""``robotctl tune``: simulated annealing over a learner's parameters on a run's experiences.

The objective of a parameter set is the parameter test's error over the last 10% of training
presentations, averaged over ``--repeats`` re-splits (:mod:`robotctl.offline.paramtest`); each
candidate's repeats run in parallel on local processes (default) or on a Dask cluster
(``--executor dask``: ``--scheduler ADDRESS``, or a ``LocalCluster`` of ``--workers``). The search
and its resumable state file are :mod:`robotctl.offline.annealing` and
:mod:`robotctl.offline.sweep`; the result is the same for a seed whichever executor runs it.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from robotctl.commands import (
    add_executor_arguments,
    check_executor_arguments,
    check_out,
    open_executor_of,
)
from robotctl.commands.evaluate import check_counts
from robotctl.common.atomic_files import write_json
from robotctl.common.progress import Progress
from robotctl.errors import ConfigError
from robotctl.offline import data as offline_data
from robotctl.offline.annealing import Schedule
from robotctl.offline.space import OFFLINE_LEARNERS
from robotctl.offline.sweep import Sweep
from robotctl.sweeps.runner import state_path

HELP = (
    "tune a learner's parameters by simulated annealing on the offline parameter test, on "
    "local processes or a Dask cluster; resumable; writes the best parameters and the history"
)
EXAMPLE = ("robotctl tune --data runs/random2000 --learner raster --iterations 40 --seed 0 "
           "--json raster-tune.json --executor dask --workers 2")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=Path, required=True, metavar="DIR",
                   help="run directory whose run.db holds the experiences")
    p.add_argument("--learner", required=True, choices=OFFLINE_LEARNERS, help="learner to tune")
    p.add_argument("--iterations", type=int, required=True, metavar="N",
                   help="candidates proposed after the default one")
    p.add_argument("--repeats", type=int, default=30,
                   help="re-splits per candidate, run in parallel (default 30)")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the splits, the learners and the annealing (default 0)")
    p.add_argument("--t0", type=float, default=0.1,
                   help="first temperature, relative to the default parameters' energy "
                   "(default 0.1)")
    p.add_argument("--t-end", type=float, default=0.002,
                   help="last temperature, relative likewise (default 0.002); geometric between")
    add_executor_arguments(p, "repeats")
    p.add_argument("--json", type=Path, required=True, metavar="OUT",
                   help="result (JSON); the sweep's state goes beside it, OUT with .state.json")
    p.add_argument("--force", action="store_true",
                   help="start over, discarding a saved sweep of other arguments")


def run(args: argparse.Namespace) -> int:
    check_counts(args)
    if args.iterations < 1:
        raise ConfigError(f"--iterations: expected an integer >= 1, got {args.iterations}")
    check_executor_arguments(args)
    try:
        schedule = Schedule(args.iterations, args.t0, args.t_end)
    except ValueError as e:
        raise ConfigError(f"--t0/--t-end: {e}") from None
    state = state_path(args.json)
    check_out(args.json, [args.data / "run.db"], "--json")
    check_out(state, [args.data / "run.db", args.json], "--json")
    transitions = offline_data.load(args.data)
    if len(transitions) < 20:
        raise ConfigError(f"{args.data}: {len(transitions)} experiences; the parameter test "
                          "needs at least 20")
    sweep = Sweep(transitions, args.learner, schedule, args.repeats, args.seed)
    sweep.load(state, force=args.force)
    progress = Progress(args.iterations + 1, f"{args.learner:>8}")
    if sweep.resumed_from:
        progress.update(sweep.resumed_from, f"resumed after {sweep.resumed_from - 1} iterations")

    def show(history: list[dict]) -> None:
        e = history[-1]
        mark = "cached" if e["cached"] else ("accept" if e["accepted"] else "reject")
        progress.update(len(history), f"E {e['energy']:.4f} {mark} best {e['best_energy']:.4f}")

    start = time.monotonic()
    with open_executor_of(args) as executor:
        sweep.run(executor, save=state, on_iteration=show)
    wall = time.monotonic() - start
    result = {**sweep.result(), "data": str(args.data), "executor": args.executor,
              "resumed_from": sweep.resumed_from, "evaluations": sweep.evaluations,
              "wall_s": round(wall, 2)}
    write_json(args.json, result)
    print(f"{args.learner}: best energy {result['best_energy']:.5f} (defaults "
          f"{result['default_energy']:.5f}) with {result['best_params']}; "
          f"{sweep.evaluations} evaluations in {wall:.1f} s")
    print(f"wrote {args.json} (state: {state})")
    return 0
