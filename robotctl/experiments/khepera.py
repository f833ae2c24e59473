"""Seed 000's Khepera comparisons, as runs of ``build(config)`` (see ``robotctl experiment``).

* **Obstacle avoidance**: the growing RBF learner with Dynamic-UPA, once with the integral RF
  (targets 0.5 / 0.1) and once with the maximum one (0.6 / 0.1), trained in the ``obstacle``
  arena and then tested greedily, as the seed's fig. 5.10, in the ``constrained`` one (a much
  smaller free surface and two 8 mm pins): collisions over ``test_moves`` greedy moves.
* **Wall following**: the RBF learner with the RF's fixed parameters ("plain") against the same
  with Dynamic-UPA (targets 0.4 / 0.2 by default), trained on the ``wall`` course and tested
  greedily, as the seed's fig. 5.14 (left), by a circular wall (the ``circle`` scenario); a run
  is *acceptable* (:func:`acceptable`) under one fixed rule for every arm,
  :data:`WALL_ACCEPTANCE`: no contact begun, the right sensor never below 0.05 (the wall not
  lost) and ``mean |d s6|`` at most 0.03 over the greedy test.

Every run's training indicators are the seed's: collisions per iteration, the average
estimator, the sum of reinforcements. Exploration: epsilon falling linearly from 0.5 to 0 over
the training episodes, random actions uniform.

Each run (a variant and a seed) is one job of a :mod:`robotctl.sweeps.runner` sweep: on any
executor, resumable from a state file, the same seeds give the same numbers.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from robotctl.learners.rbf import RBFConfig
from robotctl.loop.controller import Controller, StepRecord
from robotctl.loop.explore import ExploreConfig
from robotctl.reward.tuning import UPAConfig
from robotctl.runs.build import build, build_env
from robotctl.runs.config import RunConfig, RunSpec
from robotctl.sweeps.executors import Executor, LocalExecutor
from robotctl.sweeps.runner import Job, run_jobs
from robotctl.tasks.obstacle import INTEGRAL_RF, MAXIMUM_RF, ObstacleConfig
from robotctl.tasks.wall import WallConfig
from sim_backend.driver import SimDriver
from sim_backend.world import ROBOT_FILTER

WALL_ACCEPTANCE = {
    "test_moves": 400, "arena": "circle", "max_contacts_begun": 0, "min_s6": 0.05,
    "max_mean_abs_ds6": 0.03,
    "why": ("one rule for every arm, not the run's own final theta+ (which was 0.45 for plain "
            "Q-learning and never bound, and 0.002-0.12 under Dynamic-UPA, below a standing "
            "robot's noise): s6 below 0.05 reads nothing within ~45 mm (null 0.02 +- 0.008), the "
            "wall is lost; a hand-written follower by this wall keeps min s6 0.18-0.20 and mean "
            "|d s6| 0.018-0.021, so 0.03 is 1.5 times a good follower's and three times the IR "
            "noise's own mean |d s6| (~0.009); contact is judged by the simulator, contacts "
            "begun (a move in contact after a free one)"),
}
"""The wall-following acceptance rule, written into the experiment's JSON."""
TOUCH_M = 0.001
"""The robot is touching something when its body is this close to it, m."""
STEPS_PER_EPISODE = 200
WALL_TEST_SCENARIO = "circle"
"""Where the wall-following test runs: the seed's round wall (fig. 5.14, left)."""
OBSTACLE_VARIANTS = {"integral": (INTEGRAL_RF, 0.5, 0.1), "maximum": (MAXIMUM_RF, 0.6, 0.1)}
"""The obstacle-avoidance variants: the RF and Dynamic-UPA's targets p+ and p-."""
WALL_VARIANTS = {"plain": False, "dynamic_upa": True}
"""The wall-following variants: whether Dynamic-UPA tunes the RF while it learns."""


def acceptable(contacts_begun: int, s6: Sequence[float], ds6: Sequence[float]) -> bool:
    """Whether a greedy wall-following test meets :data:`WALL_ACCEPTANCE`: no contact begun,
    the right sensor's normalised reading ``s6`` (per move) never below 0.05, and its mean
    change ``|d s6|`` (per move) at most 0.03."""
    rule = WALL_ACCEPTANCE
    return bool(contacts_begun <= rule["max_contacts_begun"] and min(s6) >= rule["min_s6"]
                and float(np.mean(ds6)) <= rule["max_mean_abs_ds6"])


def touching(sim: SimDriver) -> bool:
    """The simulated robot's body is within :data:`TOUCH_M` of a wall or an obstacle."""
    w = sim.world
    x, y, _ = w.pose
    return w.space.point_query_nearest((x, y), w.robot.radius_m + TOUCH_M,
                                       ROBOT_FILTER) is not None


@dataclass
class Contacts:
    """Contacts of one phase of a run, move by move (:meth:`move` after each).

    A move is *in contact* when the simulator counted a bump during it or the robot ends it
    touching something (:func:`touching`); a *contact begun* is a move in contact after one that
    was not (or an episode's first): a robot trapped in a corner for 600 moves is one contact,
    not 600 (issue 20). ``distance_m`` is the distance the robot's centre was driven, the mean of
    the two wheels' travel (a turn on the spot drives none).
    """

    begun: int = 0
    moves_in_contact: int = 0
    distance_m: float = 0.0
    moves: int = 0
    _sim: SimDriver | None = None
    _bumps: int = 0
    _travel: float = 0.0
    _was: bool = False

    def watch(self, sim: SimDriver) -> None:
        """Count the moves of ``sim`` from now on."""
        self._sim, self._bumps = sim, sim.collisions
        self._travel = float(np.mean(sim.world.wheel_travel_m))
        self._was = False

    def move(self, first: bool) -> bool:
        """Count the move just made (``first``: an episode's first); whether it was in contact."""
        sim = self._sim
        now = float(np.mean(sim.world.wheel_travel_m))
        self.distance_m += now - self._travel
        self._travel = now
        contact = sim.collisions > self._bumps or touching(sim)
        self._bumps = sim.collisions
        self.begun += contact and (first or not self._was)
        self.moves_in_contact += contact
        self.moves += 1
        self._was = contact
        return contact


def _explore(episodes: int) -> ExploreConfig:
    return ExploreConfig(mode="epsilon", epsilon=0.5, epsilon_min=0.0,
                         decay_episodes=max(1, episodes - 1), sigma=0.0)


def _run(config: RunConfig, out: Path | None, watch: Callable[[StepRecord], None],
         test_driver: str) -> dict:
    """Train one configuration, then test it greedily for ``config.run.eval_episodes`` episodes
    in ``test_driver``'s arena; the indicators of both phases."""
    train = {"steps": 0, "estimator": 0.0, "reinforcement": 0.0}
    training = dataclasses.replace(config, run=dataclasses.replace(config.run, eval_episodes=0))
    contacts = {False: Contacts(), True: Contacts()}  # training, test
    with build(training, out=out, force=out is not None) as r:
        task = r.env.task
        estimator = "rho" if "rho" in task.rf.estimators else next(iter(task.rf.estimators))
        contacts[False].watch(r.env.driver.simulation)

        def hook(record: StepRecord) -> None:
            contacts[record.evaluation].move(record.step == 0)
            if not record.evaluation:
                train["steps"] += 1
                train["estimator"] += record.info[estimator]
                train["reinforcement"] += record.experience.reward
            watch(record)

        r.controller.hooks.append(hook)
        r.execute()
        testing = dataclasses.replace(training, run=dataclasses.replace(training.run,
                                                                        driver=test_driver))
        with build_env(testing) as env:
            contacts[True].watch(env.driver.simulation)
            Controller(env=env, learner=r.thread, explorer=r.controller.explorer,
                       seed=config.run.seed, hooks=[hook]).run(config.run.eval_episodes,
                                                               evaluation=True)
        dynamic = r.dynamic.to_json() if r.dynamic is not None else None
        units = getattr(r.learner, "units", None)
        parameters = dict(task.rf.parameters)
    steps = max(1, train["steps"])
    test = contacts[True]
    return {"test_collisions": test.begun, "moves_in_contact": test.moves_in_contact,
            "distance_m": round(test.distance_m, 4), "test_moves": test.moves,
            "train_collisions_per_iteration": contacts[False].begun / steps,
            "average_estimator": train["estimator"] / steps, "estimator": estimator,
            "sum_of_reinforcements": train["reinforcement"], "units": units,
            "parameters": parameters, "dynamic_upa": dynamic}


def _config(task: str, seed: int, episodes: int, test_moves: int, steps: int, reflexes: bool,
            **tables) -> RunConfig:
    spec = RunSpec(task=task, learner="rbf", episodes=episodes, seed=seed,
                   eval_episodes=max(1, round(test_moves / steps)))
    return RunConfig(run=spec, explore=_explore(episodes), rbf=RBFConfig(reflexes=reflexes),
                     **tables)


def obstacle_run(variant: str, seed: int, episodes: int, test_moves: int,
                 steps_per_episode: int, reflexes: bool, out: Path | None) -> dict:
    """One obstacle-avoidance run of ``variant`` (of :data:`OBSTACLE_VARIANTS`): trained in
    ``sim://obstacle``, tested in ``sim://constrained``, both with ``seed``."""
    rf, p_plus, p_minus = OBSTACLE_VARIANTS[variant]
    config = _config("obstacle", seed, episodes, test_moves, steps_per_episode, reflexes,
                     obstacle=ObstacleConfig(steps_per_episode=steps_per_episode, reward=rf),
                     upa=UPAConfig(p_plus=p_plus, p_minus=p_minus, dynamic=True))
    config = dataclasses.replace(config, run=dataclasses.replace(
        config.run, driver=f"sim://obstacle?seed={seed}"))
    return _run(config, out, lambda r: None, test_driver=f"sim://constrained?seed={seed}")


def wall_run(variant: str, seed: int, episodes: int, test_moves: int, steps_per_episode: int,
             reflexes: bool, out: Path | None, targets: tuple[float, float]) -> dict:
    """One wall-following run of ``variant`` (of :data:`WALL_VARIANTS`): trained on the
    ``wall`` course, tested by :data:`WALL_TEST_SCENARIO`'s wall, both with ``seed``."""
    p_plus, p_minus = targets
    config = _config("wall", seed, episodes, test_moves, steps_per_episode, reflexes,
                     wall=WallConfig(steps_per_episode=steps_per_episode),
                     upa=UPAConfig(p_plus=p_plus, p_minus=p_minus,
                                   dynamic=WALL_VARIANTS[variant]))
    s6: list[float] = []
    ds6: list[float] = []

    def watch(record: StepRecord) -> None:
        if record.evaluation:
            s6.append(record.info["right"])
            ds6.append(record.info["dright"])

    row = _run(config, out, watch, test_driver=f"sim://{WALL_TEST_SCENARIO}?seed={seed}")
    row.update(test_min_s6=float(np.min(s6)), test_mean_abs_ds6=float(np.mean(ds6)),
               acceptable=acceptable(row["test_collisions"], s6, ds6))
    return row


def _sweep(name: str, fn: Callable[..., dict], variants: Sequence[str], runs: int, seed: int,
           out: Path | None, executor: Executor | None, state: Path | None, force: bool,
           describe: Callable[[str, Any], str], **kwargs: Any) -> dict[str, list[dict]]:
    """Every (variant, seed) run of an experiment; its rows per variant, in seed order."""
    jobs = [Job(f"{v}/seed{seed + k}", fn, dict(
                variant=v, seed=seed + k, out=out / f"{v}-seed{seed + k}" if out else None,
                **kwargs))
            for v in variants for k in range(runs)]
    with executor or LocalExecutor(1) as ex:
        rows = run_jobs(jobs, ex, state=state, arguments={"experiment": name, **kwargs},
                        force=force, label=name, describe=describe)
    return {v: [rows[f"{v}/seed{seed + k}"] for k in range(runs)] for v in variants}


def obstacle_avoidance(*, runs: int, seed: int, episodes: int, test_moves: int = 1000,
                       steps_per_episode: int = STEPS_PER_EPISODE, out: Path | None = None,
                       reflexes: bool = False, executor: Executor | None = None,
                       state: Path | None = None, force: bool = False) -> dict:
    """``{"integral": {...}, "maximum": {...}}``, each with ``test_collisions`` per run and
    ``details``: every run's test and training indicators and Dynamic-UPA trajectory.

    Args:
        runs: runs per variant, with seeds ``seed``, ``seed + 1``, ...
        episodes, test_moves, steps_per_episode: training episodes, greedy test moves, moves
            per episode.
        out: a folder to keep every run's run directory in (None: none kept).
        reflexes: train with the RBF learner's learning reflexes.
        executor: where the runs run (default: one after the other in this process).
        state, force: the sweep's state file, and whether to start over
            (:func:`~robotctl.sweeps.runner.run_jobs`).
    """
    def describe(key: str, row: dict) -> str:
        return f"{key}: {row['test_collisions']} collisions, {row['units']} units"

    rows = _sweep("obstacle-avoidance", obstacle_run, list(OBSTACLE_VARIANTS), runs, seed, out,
                  executor, state, force, describe, episodes=episodes, test_moves=test_moves,
                  steps_per_episode=steps_per_episode, reflexes=reflexes)
    return {name: {"p_plus": p_plus, "p_minus": p_minus, "runs": runs,
                   "test_collisions": [r["test_collisions"] for r in rows[name]],
                   "details": rows[name]}
            for name, (_, p_plus, p_minus) in OBSTACLE_VARIANTS.items()}


def wall_following(*, runs: int, seed: int, episodes: int, test_moves: int = 400,
                   steps_per_episode: int = STEPS_PER_EPISODE, out: Path | None = None,
                   reflexes: bool = False, targets: tuple[float, float] = (0.4, 0.2),
                   executor: Executor | None = None, state: Path | None = None,
                   force: bool = False) -> dict:
    """``{"plain": {"runs", "acceptable"}, "dynamic_upa": {"runs", "acceptable"}}`` with every
    run's test figures; ``targets``: Dynamic-UPA's p+ and p-; the other arguments as
    :func:`obstacle_avoidance`'s."""
    def describe(key: str, row: dict) -> str:
        return (f"{key}: acceptable {row['acceptable']} (collisions {row['test_collisions']}, "
                f"min s6 {row['test_min_s6']:.3f}, mean |ds6| {row['test_mean_abs_ds6']:.3f})")

    rows = _sweep("wall-following", wall_run, list(WALL_VARIANTS), runs, seed, out, executor,
                  state, force, describe, episodes=episodes, test_moves=test_moves,
                  steps_per_episode=steps_per_episode, reflexes=reflexes,
                  targets=tuple(targets))
    results: dict[str, Any] = {"test_arena": WALL_TEST_SCENARIO, "acceptance": WALL_ACCEPTANCE}
    for name, dynamic in WALL_VARIANTS.items():
        results[name] = {"runs": runs, "acceptable": sum(r["acceptable"] for r in rows[name]),
                         "details": rows[name]}
        if dynamic:
            results[name].update(p_plus=targets[0], p_minus=targets[1])
    return results
