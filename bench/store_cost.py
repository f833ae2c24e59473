"""What recording costs: CPU per control step of the centre task with and without a run
directory (run.db with every experience, the checkpoint and summary.json after every episode).

Runs ``robotctl sim --task centre --learner wirefit`` in-process (lockstep clock, default
settings) for each seed, once recording nothing (the peer: the bare agent loop) and once into a
fresh run directory, and prints the process CPU per step of each and the difference.

    python -m bench.store_cost [--seeds 0 1 2] [--episodes 10]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile
import time
from pathlib import Path

from robotctl.runs.build import build
from robotctl.runs.config import RunConfig


def cpu_per_step(config: RunConfig, out: Path | None) -> float:
    with build(config, out=out) as run:
        cpu0 = time.process_time()
        summary = run.execute()
        cpu = time.process_time() - cpu0
    return 1000 * cpu / summary["steps"]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--episodes", type=int, default=10)
    args = p.parse_args()
    bare, stored = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            c = RunConfig()
            c = dataclasses.replace(c, run=dataclasses.replace(c.run, seed=seed,
                                                               episodes=args.episodes))
            bare.append(cpu_per_step(c, None))
            stored.append(cpu_per_step(c, Path(tmp) / f"seed{seed}"))
            print(f"seed {seed}: no store {bare[-1]:.3f} ms/step, run directory "
                  f"{stored[-1]:.3f} ms/step", flush=True)
    b, s = statistics.median(bare), statistics.median(stored)
    print(f"\nmedian CPU per step: agent loop alone {b:.3f} ms, with the run store {s:.3f} ms: "
          f"the store costs {s - b:+.3f} ms ({100 * (s - b) / b:+.1f}%)")


if __name__ == "__main__":
    main()
