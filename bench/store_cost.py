"""What recording costs: CPU per control step of the centre task with and without a run
directory (run.db with every experience, the checkpoint and summary.json after every episode).

Runs ``robotctl sim --task centre --learner wirefit`` in-process (lockstep clock, default
settings) for each seed, once recording nothing (the peer: the bare agent loop) and once into a
fresh run directory, and prints the process CPU per step of each and the difference.

    python -m bench.store_cost [--seeds 0 1 2] [--episodes 10] [--workers 1]

The seeds go on the executors of ``robotctl tune`` (one process per core by default; ``--workers
1`` for the figures on a quiet machine).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile
import time
from pathlib import Path

from robotctl.commands import add_executor_arguments, open_executor_of
from robotctl.runs.build import build
from robotctl.runs.config import RunConfig
from robotctl.sweeps.runner import Job, run_jobs


def cpu_per_step(config: RunConfig, out: Path | None) -> float:
    with build(config, out=out) as run:
        cpu0 = time.process_time()
        summary = run.execute()
        cpu = time.process_time() - cpu0
    return 1000 * cpu / summary["steps"]


def seed_costs(seed: int, episodes: int) -> list[float]:
    """``[CPU ms per step with no store, with a run directory]`` for ``seed``."""
    c = RunConfig()
    c = dataclasses.replace(c, run=dataclasses.replace(c.run, seed=seed, episodes=episodes))
    with tempfile.TemporaryDirectory() as tmp:
        return [cpu_per_step(c, None), cpu_per_step(c, Path(tmp) / f"seed{seed}")]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--episodes", type=int, default=10)
    add_executor_arguments(p)
    args = p.parse_args()
    jobs = [Job(f"seed{seed}", seed_costs, {"seed": seed, "episodes": args.episodes})
            for seed in args.seeds]
    with open_executor_of(args) as executor:
        done = run_jobs(jobs, executor, label="store cost", describe=lambda key, r: (
            f"{key}: no store {r[0]:.3f} ms/step, run directory {r[1]:.3f} ms/step"))
    bare, stored = [done[j.key][0] for j in jobs], [done[j.key][1] for j in jobs]
    b, s = statistics.median(bare), statistics.median(stored)
    print(f"\nmedian CPU per step: agent loop alone {b:.3f} ms, with the run store {s:.3f} ms: "
          f"the store costs {s - b:+.3f} ms ({100 * (s - b) / b:+.1f}%)")


if __name__ == "__main__":
    main()
