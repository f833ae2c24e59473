"""``robotctl evaluate``: seed 003's parameter test of one learner on a run's experiences.

See :mod:`robotctl.offline.paramtest` for the method (90/10 split per repeat, sequential
presentation, discount 0 so the true value is the recorded reward, mean absolute error, the
guessing line and its crossing). Writes the figures as strict JSON and the curve as a PNG like the
seed's Fig. 22; the repeats run in parallel on ``--workers`` local processes.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from robotctl.commands import check_out
from robotctl.common.atomic_files import write_json
from robotctl.common.progress import Progress
from robotctl.errors import ConfigError
from robotctl.offline import data as offline_data
from robotctl.offline.paramtest import Repeat, curve_points, n_train_of, run_repeat, summarise
from robotctl.offline.space import OFFLINE_LEARNERS, default_params, read_params
from robotctl.plots import error_curves
from robotctl.sweeps.executors import LocalExecutor

HELP = (
    "the offline parameter test: split a run's experiences 90/10, train a learner on the 90 one "
    "by one and score its predictions of the 10 against the best constant guess; JSON and PNG"
)
EXAMPLE = ("robotctl evaluate --data runs/random2000 --learner wirefit --repeats 30 --seed 0 "
           "--json wirefit.json")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=Path, required=True, metavar="DIR",
                   help="run directory whose run.db holds the experiences (robotctl record, "
                   "robotctl sim, a robot's run)")
    p.add_argument("--learner", required=True, choices=OFFLINE_LEARNERS, help="learner to test")
    p.add_argument("--params", type=Path, default=None, metavar="FILE",
                   help="JSON or TOML table of parameters (the names robotctl tune uses; a "
                   "tune JSON gives its best_params); default the learner's defaults")
    p.add_argument("--repeats", type=int, default=30, help="random re-splits (default 30)")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the splits and the learners (default 0)")
    p.add_argument("--every", type=int, default=1, metavar="K",
                   help="score the test set after every K-th training sample (default 1: "
                   "after each); the crossing is then found to within K samples")
    p.add_argument("--workers", type=int, default=None, metavar="K",
                   help="local processes running repeats in parallel (default: one per CPU)")
    p.add_argument("--json", type=Path, required=True, metavar="OUT", help="figures (JSON)")
    p.add_argument("--png", type=Path, default=None, metavar="FILE",
                   help="curve plot (default: OUT with .png)")


def check_counts(args: argparse.Namespace) -> None:
    """The integer options every offline command shares."""
    for name, low in (("repeats", 1), ("seed", 0), ("every", 1), ("workers", 1)):
        value = getattr(args, name, None)
        if value is not None and value < low:
            raise ConfigError(f"--{name}: expected an integer >= {low}, got {value}")


def run(args: argparse.Namespace) -> int:
    check_counts(args)
    png = args.png or args.json.with_suffix(".png")
    check_out(args.json, [args.data / "run.db"], "--json")
    check_out(png, [args.data / "run.db", args.json], "--png")
    params = default_params(args.learner)
    if args.params is not None:
        params.update(read_params(args.params, args.learner))
    transitions = offline_data.load(args.data)
    if len(transitions) < 20:
        raise ConfigError(f"{args.data}: {len(transitions)} experiences; the parameter test "
                          "needs at least 20 (a 10% test set of 2)")
    points = curve_points(n_train_of(len(transitions)), args.every)
    tasks = [Repeat(transitions, args.learner, params, args.seed, r, tuple(int(p) for p in points))
             for r in range(args.repeats)]
    progress = Progress(args.repeats, f"{args.learner:>8}")
    start = time.monotonic()
    workers = min(args.workers or os.cpu_count() or 1, args.repeats)
    with LocalExecutor(workers) as executor:
        results = executor.map(run_repeat, tasks, lambda k: progress.update(k, "repeats"))
    wall = time.monotonic() - start
    figures = summarise(points, results)
    data = {
        "data": str(args.data), "learner": args.learner, "params": params,
        "repeats": args.repeats, "seed": args.seed, "every": args.every,
        "transitions": len(transitions), "dropped": transitions.dropped,
        "train": int(points[-1]), "test": len(transitions) - int(points[-1]),
        "metric": "mean absolute error", "discount": 0.0, **figures,
        "wall_s": round(wall, 2), "workers": workers,
    }
    write_json(args.json, data)
    error_curves({args.learner: data}, png, title=f"{args.data}: {args.repeats} repeats, seed "
                 f"{args.seed}")
    crossing = figures["crossing_sample"]
    crossed = (f"crosses it at sample {crossing} of {data['train']}" if crossing is not None
               else f"stays above it for all {data['train']} samples")
    print(f"{args.learner}: guessing line {figures['guess_error']:.4f}; {crossed}; error over "
          f"the last 10% {figures['tail_error']:.4f}; {wall:.1f} s")
    print(f"wrote {args.json} and {png}")
    return 0
