"""The obstacle bar against hand-written rules: contacts in the constrained arena.

The experiment (``robotctl experiment obstacle-avoidance``) asks the learned obstacle avoidance
for 0 contacts begun over 1000 greedy moves in ``sim://constrained``. This script drives the
same task, actions (a turn of up to 90 deg, then 20 mm) and test episodes (the evaluation starts
and noise of each seed, 5 episodes of 200 moves, :func:`robotctl.experiments.khepera.
greedy_test`) with reactive rules written by hand on the eight IR readings
(:mod:`robotctl.experiments.khepera_rules`, which the experiment's ``hand_rule`` arm shares),
and prints their contacts per seed beside the experiment's learning arms, so one can see whether
the bar is within reach of a reactive policy in this simulator at all.

Rules (``s``: the readings in [0, 1], index 0 the left sensor, 5 the right one):

* ``away-90``: when the front pair reads above 0.15, turn 90 deg away from the side whose
  three sensors read more; a front-diagonal above 0.3 turns 45 deg away, a side above 0.5
  turns 18 deg away; otherwise straight on.
* ``away-67``: the same with 67.5 deg instead of 90 (the best of the turn sizes tried).
* ``freest``: of the five directions of the five front sensors, steer the one whose reading
  (with 0.7 of its neighbours') is lowest once anything ahead reads above 0.1.

    python -m bench.khepera_rules                 # rules and learning arms, seeds 0-4: ~2 min
    python -m bench.khepera_rules --no-learner    # the rules only: ~10 s
"""

from __future__ import annotations

import argparse

import numpy as np

from bench.machine import describe
from robotctl.commands import add_executor_arguments, open_executor_of
from robotctl.experiments.khepera import STEPS_PER_EPISODE, arm_run, greedy_test
from robotctl.experiments.khepera_rules import OBSTACLE_RULES
from robotctl.runs.config import RunConfig, RunSpec
from robotctl.sweeps.runner import Job, run_jobs

MOVES = 1000
LEARNING_ARMS = ("learned", "seed000_maximum", "seed000_integral")


def collisions(rule: str, seed: int) -> int:
    """Contacts begun of the rule ``rule`` (of :data:`OBSTACLE_RULES`) over the test's 1000
    moves in the constrained arena."""
    config = RunConfig(run=RunSpec(task="obstacle", seed=seed))
    return greedy_test(lambda s: np.array([OBSTACLE_RULES[rule](s)]), config,
                       f"sim://constrained?seed={seed}", MOVES).begun


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m bench.khepera_rules",
                                description=__doc__.split("\n\n")[0],
                                epilog="example: python -m bench.khepera_rules --no-learner")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4],
                   help="seeds of the test episodes (and of the learner's runs); default 0-4")
    p.add_argument("--no-learner", action="store_true", help="skip the learner's runs")
    add_executor_arguments(p)
    args = p.parse_args(argv)
    if min(args.seeds) < 0:
        p.error(f"--seeds: expected integers >= 0, got {min(args.seeds)}")
    print(describe())
    jobs = [Job(f"{name}/seed{s}", collisions, {"rule": name, "seed": s})
            for name in OBSTACLE_RULES for s in args.seeds]
    learners = [] if args.no_learner else list(LEARNING_ARMS)
    # one run each, so a seed's row is that seed's experiment
    jobs += [Job(f"learner, {name}/seed{s}", arm_run,
                 {"task": "obstacle", "arm": name, "seed": s, "test_moves": MOVES,
                  "steps_per_episode": STEPS_PER_EPISODE, "reflexes": False, "out": None,
                  "curve": False})
             for name in learners for s in args.seeds]
    with open_executor_of(args) as executor:
        done = run_jobs(jobs, executor, label="khepera rules")
    rows = {name: [done[f"{name}/seed{s}"] for s in args.seeds] for name in OBSTACLE_RULES}
    rows.update({f"learner, {name}": [done[f"learner, {name}/seed{s}"]["test_collisions"]
                                      for s in args.seeds] for name in learners})
    print(f"contacts begun over {MOVES} moves in sim://constrained, seeds "
          f"{' '.join(map(str, args.seeds))} (the bar: 0 in most, median 0, none above 5)")
    for name, counts in rows.items():
        zero = sum(c == 0 for c in counts)
        print(f"  {name:<20} {' '.join(f'{c:4d}' for c in counts)}   zero in {zero}")


if __name__ == "__main__":
    main()
