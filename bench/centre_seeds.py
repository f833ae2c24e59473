"""The centre task's acceptance figures: wire fitting beside the raster Q-table and random.

Runs ``robotctl sim --task centre --episodes 30`` for each learner and seed (in-process, the
default settings, lockstep clock) and prints, per seed, the mean final distance over episodes
26-30 and the CPU milliseconds per control step (simulator + camera + classifier + learning),
then the median and the worst seed.

    python -m bench.centre_seeds [--seeds 0 1 2 3 4] [--learners wirefit raster random]

The runs go on the executors of ``robotctl tune`` (``--executor``, ``--workers``: one process
per core by default) and resume from ``OUT/centre_seeds.state.json``; for the CPU figures on a
quiet machine, ``--workers 1``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
from pathlib import Path

from robotctl.commands import add_executor_arguments, open_executor_of
from robotctl.commands.sim import tail_mean
from robotctl.runs.build import build
from robotctl.runs.config import RunConfig, load_config
from robotctl.sweeps.runner import Job, run_jobs


def centre_run(config: RunConfig, learner: str, seed: int, episodes: int, out: Path) -> list:
    """One learner's run of the centre task: ``[final distance over the last five episodes,
    CPU ms per step, wall s]``."""
    spec = dataclasses.replace(config.run, task="centre", learner=learner, episodes=episodes,
                               seed=seed)
    with build(dataclasses.replace(config, run=spec), out=out, force=True) as run:
        summary = run.execute()
    timing = json.loads((out / "timing.json").read_text())
    return [tail_mean(summary, episodes - 4, episodes), timing["cpu_ms_per_step"],
            summary["wall_s"]]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--learners", nargs="+", default=["wirefit", "raster", "random"])
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--out", type=Path, default=Path("runs/centre-seeds"))
    p.add_argument("--config", type=Path, default=None, help="TOML run parameters (default: none)")
    add_executor_arguments(p)
    p.add_argument("--force", action="store_true", help="start over (the sweep's state is "
                   "OUT/centre_seeds.state.json)")
    args = p.parse_args()
    config = load_config(args.config)
    first, last = args.episodes - 4, args.episodes
    jobs = [Job(f"{learner}/seed{seed}", centre_run,
                {"config": config, "learner": learner, "seed": seed, "episodes": args.episodes,
                 "out": args.out / f"{learner}-seed{seed}"})
            for learner in args.learners for seed in args.seeds]
    args.out.mkdir(parents=True, exist_ok=True)
    with open_executor_of(args) as executor:
        rows = run_jobs(jobs, executor, state=args.out / "centre_seeds.state.json",
                        arguments={"config": config.to_json(), "episodes": args.episodes},
                        force=args.force, label="centre",
                        describe=lambda key, r: f"{key}: {r[0]:.4f}, {r[1]:.2f} ms CPU/step")
    table = {learner: {seed: rows[f"{learner}/seed{seed}"] for seed in args.seeds}
             for learner in args.learners}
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
