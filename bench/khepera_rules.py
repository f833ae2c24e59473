"""Issue 8's obstacle bar against hand-written rules: collisions in the constrained arena.

The bar asks the learned obstacle avoidance (maximum estimator) for zero collisions over 1000
greedy moves in ``sim://constrained`` for at least 4 of 5 seeds. This script drives the same
task, actions (a turn of up to 90 deg, then 20 mm) and test episodes (the evaluation starts and
noise of seeds 0-4, 5 episodes of 200 moves) with reactive rules written by hand on the eight
IR readings, and prints their collisions per seed beside the learner's
(``robotctl experiment obstacle-avoidance``, both estimators), so one can see whether the bar
is within reach of a reactive policy in this simulator at all.

Rules (``s``: the readings in [0, 1], index 0 the left sensor, 5 the right one):

* ``away-90``: when the front pair reads above 0.15, turn 90 deg away from the side whose
  three sensors read more; a front-diagonal above 0.3 turns 45 deg away, a side above 0.5
  turns 18 deg away; otherwise straight on.
* ``away-67``: the same with 67.5 deg instead of 90 (the best of the turn sizes tried).
* ``freest``: of the five directions of the five front sensors, steer the one whose reading
  (with 0.7 of its neighbours') is lowest once anything ahead reads above 0.1.

    python -m bench.khepera_rules                 # rules and learner, seeds 0-4: ~2.5 min
    python -m bench.khepera_rules --no-learner    # the rules only: ~35 s
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import numpy as np

from bench.machine import describe
from robotctl.commands import add_executor_arguments, open_executor_of
from robotctl.experiments.khepera import OBSTACLE_VARIANTS, STEPS_PER_EPISODE, obstacle_run
from robotctl.runs.build import build_env
from robotctl.runs.config import RunConfig, RunSpec
from robotctl.sweeps.runner import Job, run_jobs
from robotctl.tasks.obstacle import MAXIMUM_RF, ObstacleConfig

Rule = Callable[[np.ndarray], float]
EPISODES, MOVES = 5, 200


def away(turn: float) -> Rule:
    """Turn ``turn`` (action units, 1 = 90 deg) away from the busier side when blocked ahead."""
    def rule(s: np.ndarray) -> float:
        side = 1.0 if s[3] + s[4] + s[5] >= s[0] + s[1] + s[2] else -1.0
        if max(s[2], s[3]) > 0.15:
            return turn * side
        if max(s[1], s[4]) > 0.3:
            return 0.5 * side
        return 0.2 * side if max(s[0], s[5]) > 0.5 else 0.0
    return rule


def freest(s: np.ndarray) -> float:
    """Steer the least-read of the five front directions once anything ahead is near."""
    ahead = np.array([s[0], s[1], max(s[2], s[3]), s[4], s[5]])
    if ahead[2] < 0.1 and max(s[1], s[4]) < 0.1:
        return 0.0
    spread = np.maximum(ahead, 0.7 * np.maximum(np.r_[ahead[1:], 0.0], np.r_[0.0, ahead[:-1]]))
    directions = np.array([1.0, 0.5, 0.0, -0.5, -1.0])
    return float(directions[int(np.argmin(spread + 0.01 * np.abs(directions)))])


RULES: dict[str, Rule] = {"away-90": away(1.0), "away-67": away(0.75), "freest": freest}


def collisions(rule: str, seed: int) -> int:
    """Collisions of the rule ``rule`` (of :data:`RULES`) over the test's 1000 moves in the
    constrained arena."""
    config = RunConfig(run=RunSpec(task="obstacle", driver=f"sim://constrained?seed={seed}",
                                   seed=seed), obstacle=ObstacleConfig(reward=MAXIMUM_RF))
    with build_env(config) as env:
        for _ in range(EPISODES):
            s, _ = env.reset(options={"evaluation": True})
            for _ in range(MOVES):
                s, *_ = env.step(np.array([RULES[rule](s)]))
        return env.driver.simulation.collisions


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
            for name in RULES for s in args.seeds]
    learners = [] if args.no_learner else list(OBSTACLE_VARIANTS)
    # one run each, so a seed's row is that seed's experiment
    jobs += [Job(f"learner, {name}/seed{s}", obstacle_run,
                 {"variant": name, "seed": s, "episodes": 10, "test_moves": 1000,
                  "steps_per_episode": STEPS_PER_EPISODE, "reflexes": False, "out": None})
             for name in learners for s in args.seeds]
    with open_executor_of(args) as executor:
        done = run_jobs(jobs, executor, label="khepera rules")
    rows = {name: [done[f"{name}/seed{s}"] for s in args.seeds] for name in RULES}
    rows.update({f"learner, {name}": [done[f"learner, {name}/seed{s}"]["test_collisions"]
                                      for s in args.seeds] for name in learners})
    print(f"collisions over {EPISODES * MOVES} moves in sim://constrained, seeds "
          f"{' '.join(map(str, args.seeds))} (the bar: 0 for at least 4 of 5)")
    for name, counts in rows.items():
        zero = sum(c == 0 for c in counts)
        print(f"  {name:<20} {' '.join(f'{c:4d}' for c in counts)}   zero in {zero}")


if __name__ == "__main__":
    main()
