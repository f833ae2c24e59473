"""Seed 000's Khepera comparisons, as runs of ``build(config)`` (see ``robotctl experiment``).

* **Obstacle avoidance**: the growing RBF learner with Dynamic-UPA, once with the integral RF
  (targets 0.5 / 0.1) and once with the maximum one (0.6 / 0.1), trained in the ``obstacle``
  arena and then tested greedily, as the seed's fig. 5.10, in the ``constrained`` one (a much
  smaller free surface and two 8 mm pins): collisions over ``test_moves`` greedy moves.
* **Wall following**: the RBF learner with the RF's fixed parameters ("plain") against the same
  with Dynamic-UPA (targets 0.4 / 0.2 by default), trained on the ``wall`` course and tested
  greedily, as the seed's fig. 5.14 (left), by a circular wall (the ``circle`` scenario); a run
  is *acceptable* (:func:`acceptable`) when its greedy test follows the right wall: no bump,
  the right sensor never loses the wall (``s6`` above :data:`S6_ZERO`) and ``mean |d s6|`` at
  most :data:`DS6_FACTOR` times the final theta+.

Every run's training indicators are the seed's: collisions per iteration, the average
estimator, the sum of reinforcements. Exploration: epsilon falling linearly from 0.5 to 0 over
the training episodes, random actions uniform.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from robotctl.learners.rbf import RBFConfig
from robotctl.loop.controller import Controller, StepRecord
from robotctl.loop.explore import ExploreConfig
from robotctl.reward.tuning import UPAConfig
from robotctl.runs.build import build, build_env
from robotctl.runs.config import RunConfig, RunSpec
from robotctl.tasks.obstacle import INTEGRAL_RF, MAXIMUM_RF, ObstacleConfig
from robotctl.tasks.wall import WallConfig

S6_ZERO = 0.05
"""Normalised right-sensor reading below which the wall is lost (nothing within ~45 mm)."""
DS6_FACTOR = 1.5
"""How far above theta+ the test's mean |d s6| may be and still count as "near" it."""
STEPS_PER_EPISODE = 200
WALL_TEST_SCENARIO = "circle"
"""Where the wall-following test runs: the seed's round wall (fig. 5.14, left)."""


def acceptable(collisions: int, s6: Sequence[float], ds6: Sequence[float],
               theta_plus: float) -> bool:
    """Whether a greedy wall-following test is the seed's acceptable behaviour: no bump
    (``collisions``), the right sensor's normalised reading ``s6`` (per move) never below
    :data:`S6_ZERO`, and its mean change ``|d s6|`` (per move) at most :data:`DS6_FACTOR`
    times ``theta_plus``."""
    return bool(collisions == 0 and min(s6) > S6_ZERO
                and float(np.mean(ds6)) <= DS6_FACTOR * theta_plus)


def _explore(episodes: int) -> ExploreConfig:
    return ExploreConfig(mode="epsilon", epsilon=0.5, epsilon_min=0.0,
                         decay_episodes=max(1, episodes - 1), sigma=0.0)


def _run(config: RunConfig, out: Path | None, watch: Callable[[StepRecord], None],
         test_driver: str) -> dict:
    """Train one configuration, then test it greedily for ``config.run.eval_episodes`` episodes
    in ``test_driver``'s arena; the indicators of both phases."""
    train = {"collisions": 0, "steps": 0, "estimator": 0.0, "reinforcement": 0.0}
    test = {"collisions": 0, "steps": 0}
    training = dataclasses.replace(config, run=dataclasses.replace(config.run, eval_episodes=0))
    with build(training, out=out, force=out is not None) as r:
        task = r.env.task
        estimator = "rho" if "rho" in task.rf.estimators else next(iter(task.rf.estimators))
        sim = r.env.driver.simulation
        counted = {"sim": sim, "collisions": sim.collisions}  # the arena of the current phase

        def hook(record: StepRecord) -> None:
            phase = test if record.evaluation else train
            phase["collisions"] += counted["sim"].collisions - counted["collisions"]
            counted["collisions"] = counted["sim"].collisions
            phase["steps"] += 1
            if not record.evaluation:
                train["estimator"] += record.info[estimator]
                train["reinforcement"] += record.experience.reward
            watch(record)

        r.controller.hooks.append(hook)
        r.execute()
        testing = dataclasses.replace(training, run=dataclasses.replace(training.run,
                                                                        driver=test_driver))
        with build_env(testing) as env:
            sim = env.driver.simulation
            counted.update(sim=sim, collisions=sim.collisions)
            Controller(env=env, learner=r.thread, explorer=r.controller.explorer,
                       seed=config.run.seed, hooks=[hook]).run(config.run.eval_episodes,
                                                               evaluation=True)
        dynamic = r.dynamic.to_json() if r.dynamic is not None else None
        units = getattr(r.learner, "units", None)
        parameters = dict(task.rf.parameters)
    steps = max(1, train["steps"])
    return {"test_collisions": test["collisions"], "test_moves": test["steps"],
            "train_collisions_per_iteration": train["collisions"] / steps,
            "average_estimator": train["estimator"] / steps, "estimator": estimator,
            "sum_of_reinforcements": train["reinforcement"], "units": units,
            "parameters": parameters, "dynamic_upa": dynamic}


def _config(task: str, seed: int, episodes: int, test_moves: int, steps: int, reflexes: bool,
            **tables) -> RunConfig:
    spec = RunSpec(task=task, learner="rbf", episodes=episodes, seed=seed,
                   eval_episodes=max(1, round(test_moves / steps)))
    return RunConfig(run=spec, explore=_explore(episodes), rbf=RBFConfig(reflexes=reflexes),
                     **tables)


def obstacle_avoidance(*, runs: int, seed: int, episodes: int, test_moves: int = 1000,
                       steps_per_episode: int = STEPS_PER_EPISODE, out: Path | None = None,
                       reflexes: bool = False,
                       progress: Callable[[str], None] = lambda line: None) -> dict:
    """``{"integral": {...}, "maximum": {...}}``, each with ``test_collisions`` per run and
    ``details``: every run's test and training indicators and Dynamic-UPA trajectory
    (``reflexes``: train with the RBF learner's learning reflexes)."""
    results = {}
    variants = {"integral": (INTEGRAL_RF, 0.5, 0.1), "maximum": (MAXIMUM_RF, 0.6, 0.1)}
    for name, (rf, p_plus, p_minus) in variants.items():
        rows = []
        for k in range(runs):
            config = _config("obstacle", seed + k, episodes, test_moves, steps_per_episode,
                             reflexes,
                             obstacle=ObstacleConfig(steps_per_episode=steps_per_episode,
                                                     reward=rf),
                             upa=UPAConfig(p_plus=p_plus, p_minus=p_minus, dynamic=True))
            config = dataclasses.replace(config, run=dataclasses.replace(
                config.run, driver=f"sim://obstacle?seed={seed + k}"))
            row = _run(config, out / f"{name}-seed{seed + k}" if out else None, lambda r: None,
                       test_driver=f"sim://constrained?seed={seed + k}")
            rows.append(row)
            progress(f"obstacle {name} seed {seed + k}: {row['test_collisions']} collisions in "
                     f"{row['test_moves']} greedy moves, {row['units']} units")
        results[name] = {"p_plus": p_plus, "p_minus": p_minus, "runs": runs,
                         "test_collisions": [r["test_collisions"] for r in rows],
                         "details": rows}
    return results


def wall_following(*, runs: int, seed: int, episodes: int, test_moves: int = 400,
                   steps_per_episode: int = STEPS_PER_EPISODE, out: Path | None = None,
                   reflexes: bool = False, targets: tuple[float, float] = (0.4, 0.2),
                   progress: Callable[[str], None] = lambda line: None) -> dict:
    """``{"plain": {"runs", "acceptable"}, "dynamic_upa": {"runs", "acceptable"}}`` with every
    run's test figures (``reflexes``: train with the RBF learner's learning reflexes;
    ``targets``: Dynamic-UPA's p+ and p-)."""
    p_plus, p_minus = targets
    results = {"test_arena": WALL_TEST_SCENARIO}
    for name, dynamic in (("plain", False), ("dynamic_upa", True)):
        rows = []
        for k in range(runs):
            config = _config("wall", seed + k, episodes, test_moves, steps_per_episode, reflexes,
                             wall=WallConfig(steps_per_episode=steps_per_episode),
                             upa=UPAConfig(p_plus=p_plus, p_minus=p_minus, dynamic=dynamic))
            s6: list[float] = []
            ds6: list[float] = []

            def watch(record: StepRecord, s6=s6, ds6=ds6) -> None:
                if record.evaluation:
                    s6.append(record.info["right"])
                    ds6.append(record.info["dright"])

            row = _run(config, out / f"{name}-seed{seed + k}" if out else None, watch,
                       test_driver=f"sim://{WALL_TEST_SCENARIO}?seed={seed + k}")
            theta_plus = row["parameters"]["theta_plus"]
            row.update(test_min_s6=float(np.min(s6)), test_mean_abs_ds6=float(np.mean(ds6)),
                       acceptable=acceptable(row["test_collisions"], s6, ds6, theta_plus))
            rows.append(row)
            progress(f"wall {name} seed {seed + k}: acceptable {row['acceptable']} (collisions "
                     f"{row['test_collisions']}, min s6 {row['test_min_s6']:.3f}, mean |ds6| "
                     f"{row['test_mean_abs_ds6']:.3f}, theta+ {theta_plus:.3f})")
        results[name] = {"runs": runs, "acceptable": sum(r["acceptable"] for r in rows),
                         "details": rows}
        if dynamic:
            results[name].update(p_plus=p_plus, p_minus=p_minus)
    return results
