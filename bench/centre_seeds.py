"""The centre task's acceptance figures: wire fitting beside the raster Q-table and random.

Runs ``robotctl sim --task centre --episodes 30`` for each learner and seed (in-process, the
default settings, lockstep clock) and prints, per seed, the mean final distance over episodes
26-30 and the CPU milliseconds per control step (simulator + camera + classifier + learning),
then the median and the worst seed.

    python -m bench.centre_seeds [--seeds 0 1 2 3 4] [--learners wirefit raster random]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
from pathlib import Path

from robotctl.commands.sim import tail_mean
from robotctl.runs.build import build
from robotctl.runs.config import load_config


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--learners", nargs="+", default=["wirefit", "raster", "random"])
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--out", type=Path, default=Path("runs/centre-seeds"))
    p.add_argument("--config", type=Path, default=None, help="TOML run parameters (default: none)")
    args = p.parse_args()
    config = load_config(args.config)
    first, last = args.episodes - 4, args.episodes
    table: dict[str, dict[int, tuple[float, float, float]]] = {}
    for learner in args.learners:
        table[learner] = {}
        for seed in args.seeds:
            out = args.out / f"{learner}-seed{seed}"
            spec = dataclasses.replace(config.run, task="centre", learner=learner,
                                       episodes=args.episodes, seed=seed)
            with build(dataclasses.replace(config, run=spec), out=out, force=True) as run:
                summary = run.execute()
            timing = json.loads((out / "timing.json").read_text())
            row = (tail_mean(summary, first, last), timing["cpu_ms_per_step"], summary["wall_s"])
            table[learner][seed] = row
            print(f"{learner:>8} seed {seed}: final distance (ep {first}-{last}) {row[0]:.4f}, "
                  f"{row[1]:.2f} ms CPU/step, {row[2]:.1f} s", flush=True)
    print(f"\nmean final distance over episodes {first}-{last} (lower is better)")
    print("seed   " + "".join(f"{name:>12}" for name in args.learners))
    for seed in args.seeds:
        print(f"{seed:<7}" + "".join(f"{table[n][seed][0]:12.4f}" for n in args.learners))
    for label, fn in (("median", statistics.median), ("max", max)):
        print(f"{label:<7}" + "".join(
            f"{fn(r[0] for r in table[n].values()):12.4f}" for n in args.learners))
    print("ms/step" + "".join(
        f"{statistics.median(r[1] for r in table[n].values()):12.2f}" for n in args.learners))


if __name__ == "__main__":
    main()
