"""Khepera obstacle avoidance and wall following, arm against arm (``robotctl experiment``).

Every arm of an experiment is run for seeds ``seed .. seed + runs - 1``; a run is one job of a
:mod:`robotctl.sweeps.runner` sweep (any executor, resumable from a state file; the same seeds
give the same numbers). Arms:

* ``learned``: the default learner, Q-learning on a compact IR state
  (:mod:`robotctl.learners.compact`) with the contact-penalising RFs (:data:`~robotctl.tasks.
  obstacle.CONTACT_RF`; :data:`~robotctl.tasks.wall.WALL_CONTACT_RF` with theta+ at the
  acceptance rule's 0.03, so only a steady right sensor is rewarded), trained for
  :data:`LEARNED_MOVES` moves, epsilon from 0.5;
* ``hand_rule``: a hand-written rule (:mod:`robotctl.experiments.khepera_rules`: ``freest``,
  ``right_wall_follower``), nothing learned;
* ``random`` (obstacle): uniform random turns;
* seed 000's own configuration (the preset ``seed000``): its growing RBF network with its RFs,
  2000 training moves, Dynamic-UPA: ``seed000_integral`` (integral RF, targets 0.5 / 0.1) and
  ``seed000_maximum`` (maximum RF, 0.6 / 0.1) for obstacle avoidance; ``plain`` (the RF's
  parameters fixed) and ``dynamic_upa`` (targets 0.4 / 0.2 by default) for wall following.

Obstacle avoidance trains in the ``obstacle`` arena and tests greedily, as the seed's fig. 5.10,
in the ``constrained`` one (a seventh of the free surface, two 8 mm pins): per run
``test_collisions`` (contacts begun, :class:`Contacts`) over ``test_moves`` greedy moves,
``moves_in_contact`` and ``distance_m``. Wall following trains on the ``wall`` course and tests
by the round wall of ``circle`` (fig. 5.14, left): a run is *acceptable* (:func:`acceptable`)
under one fixed rule for every arm, :data:`WALL_ACCEPTANCE`.

A learning arm's *curve*: its greedy policy after 250, 500, 1000, ... training moves
(:data:`CURVE_MOVES`), each tested like the final one; ``moves_to_criterion`` is the first point
from which every later one has at most :data:`CRITERION` contacts per 1000 test moves (None:
never). The seed arms keep the seed's training indicators (collisions per iteration, the
average estimator, the sum of reinforcements). Exploration: epsilon falling linearly to 0 over
the training episodes, random actions uniform.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from robotctl.common.seeding import generator
from robotctl.experiments.khepera_rules import freest, right_wall_follower
from robotctl.learners.compact import CompactConfig
from robotctl.learners.rbf import RBFConfig
from robotctl.loop.controller import StepRecord
from robotctl.loop.explore import ExploreConfig
from robotctl.reward.tuning import UPAConfig
from robotctl.runs.build import build, build_env
from robotctl.runs.config import RunConfig, RunSpec
from robotctl.sweeps.executors import Executor, LocalExecutor
from robotctl.sweeps.runner import Job, run_jobs
from robotctl.tasks.obstacle import CONTACT_RF, INTEGRAL_RF, MAXIMUM_RF, ObstacleConfig
from robotctl.tasks.wall import WALL_CONTACT_RF, WALL_RF, WallConfig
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
OBSTACLE_ARMS = ("learned", "hand_rule", "random", "seed000_maximum", "seed000_integral")
WALL_ARMS = ("learned", "hand_rule", "plain", "dynamic_upa")
PRESETS = {
    "default": {"obstacle": ("learned", "hand_rule"), "wall": WALL_ARMS},
    "seed000": {"obstacle": ("hand_rule", "seed000_integral", "seed000_maximum"),
                "wall": ("hand_rule", "plain", "dynamic_upa")},
}
"""The arms each preset runs when ``arms`` is not given (``hand_rule`` is always run)."""
SEED000_OBSTACLE = {"seed000_integral": (INTEGRAL_RF, 0.5, 0.1),
                    "seed000_maximum": (MAXIMUM_RF, 0.6, 0.1)}
"""Seed 000's obstacle arms: the RF and Dynamic-UPA's targets p+ and p-."""
SEED000_EPISODES = 10
"""Seed 000's training: 10 episodes of 200 moves (2000 iterations)."""
LEARNED_MOVES = {"obstacle": 4000, "wall": 12000}
"""Training moves of the ``learned`` arm, per task."""
CURVE_MOVES = (250, 500, 1000, 1500, 2000, 3000, 4000, 6000, 8000, 12000, 16000, 20000)
"""Training moves after which a learning arm's greedy policy is tested for its curve."""
CRITERION = 2
"""Contacts per 1000 greedy test moves a policy must stay at or under (its curve's criterion)."""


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


def _explore(episodes: int, epsilon: float) -> ExploreConfig:
    return ExploreConfig(mode="epsilon", epsilon=epsilon, epsilon_min=0.0,
                         decay_episodes=max(1, episodes - 1), sigma=0.0)


def moves_to_criterion(moves: Sequence[int], collisions: Sequence[int],
                       bar: int = CRITERION) -> int | None:
    """The first of ``moves`` from which every later test (``collisions``, per point) has at
    most ``bar`` contacts; None when the last has more."""
    first = None
    for m, c in zip(moves, collisions, strict=True):
        if c > bar:
            first = None
        elif first is None:
            first = m
    return first


def greedy_test(act: Callable[[np.ndarray], np.ndarray], config: RunConfig, driver: str,
                moves: int, watch: Callable[[dict], None] | None = None) -> Contacts:
    """Drive ``act`` (readings -> action) for ``moves`` moves in ``driver``'s arena, in the
    evaluation episodes of ``config``'s task (their starts and noise of its seed, episode after
    episode); its contacts. ``watch`` sees every step's info."""
    testing = dataclasses.replace(config, run=dataclasses.replace(config.run, driver=driver))
    contacts = Contacts()
    with build_env(testing) as env:
        contacts.watch(env.driver.simulation)
        episode = 0
        while contacts.moves < moves:
            s, _ = env.reset(options={"episode": episode, "evaluation": True})
            for step in range(env.task.steps_per_episode):
                s, _, terminated, truncated, info = env.step(np.asarray(act(s), float))
                contacts.move(first=step == 0)
                if watch is not None:
                    watch(info)
                if terminated or truncated or contacts.moves >= moves:
                    break
            episode += 1
    return contacts


def _train(config: RunConfig, out: Path | None, curve: Sequence[int]) -> dict:
    """Train ``config`` (no evaluation episodes); its final greedy policy, the policies at the
    ``curve`` points and the seed's training indicators."""
    train = {"steps": 0, "estimator": 0.0, "reinforcement": 0.0}
    contacts = Contacts()
    policies = {}
    with build(config, out=out, force=out is not None) as r:
        task = r.env.task
        estimator = "rho" if "rho" in task.rf.estimators else next(iter(task.rf.estimators))
        contacts.watch(r.env.driver.simulation)

        def hook(record: StepRecord) -> None:
            contacts.move(record.step == 0)
            if train["steps"] in curve and record.policy is not None:
                policies[train["steps"]] = record.policy
            train["steps"] += 1
            train["estimator"] += record.info[estimator]
            train["reinforcement"] += record.experience.reward

        r.controller.hooks.append(hook)
        r.execute()
        policy = r.learner.snapshot()
        dynamic = r.dynamic.to_json() if r.dynamic is not None else None
        units = getattr(r.learner, "units", None)
        parameters = dict(task.rf.parameters)
    steps = max(1, train["steps"])
    return {"policy": policy, "curve": policies, "row": {
        "training_moves": train["steps"], "train_collisions_per_iteration": contacts.begun / steps,
        "average_estimator": train["estimator"] / steps, "estimator": estimator,
        "sum_of_reinforcements": train["reinforcement"], "units": units,
        "parameters": parameters, "dynamic_upa": dynamic}}


def _config(task: str, seed: int, learner: str, episodes: int, steps: int, driver: str,
            epsilon: float, **tables: Any) -> RunConfig:
    spec = RunSpec(task=task, learner=learner, episodes=episodes, seed=seed, eval_episodes=0,
                   driver=driver)
    return RunConfig(run=spec, explore=_explore(episodes, epsilon), **tables)


def _learning_config(task: str, arm: str, seed: int, steps: int, reflexes: bool,
                     targets: tuple[float, float], theta: tuple[float, float] | None,
                     episodes: int | None = None) -> RunConfig:
    """The training configuration of a learning arm of ``task`` (``episodes``: its training
    episodes; None: the arm's own, :data:`LEARNED_MOVES` or :data:`SEED000_EPISODES`)."""
    arena = f"sim://{task}?seed={seed}"
    if arm == "learned":
        episodes = episodes or max(1, math.ceil(LEARNED_MOVES[task] / steps))
        if task == "obstacle":
            return _config(task, seed, "compact", episodes, steps, arena, 0.5,
                           obstacle=ObstacleConfig(steps_per_episode=steps, reward=CONTACT_RF),
                           compact=CompactConfig())
        smooth = dataclasses.replace(WALL_CONTACT_RF, parameters={
            **WALL_CONTACT_RF.parameters, "theta_plus": WALL_ACCEPTANCE["max_mean_abs_ds6"]})
        return _config(task, seed, "compact", episodes, steps, arena, 0.5,
                       wall=WallConfig(steps_per_episode=steps, reward=smooth),
                       compact=CompactConfig(features="right_wall", mirror=False,
                                             turns=(1.0, 0.5, 0.2, 0.0, -0.2, -0.5, -1.0)))
    rbf = RBFConfig(reflexes=reflexes)
    if task == "obstacle":
        rf, p_plus, p_minus = SEED000_OBSTACLE[arm]
        return _config(task, seed, "rbf", episodes or SEED000_EPISODES, steps, arena, 0.5,
                       rbf=rbf, obstacle=ObstacleConfig(steps_per_episode=steps, reward=rf),
                       upa=UPAConfig(p_plus=p_plus, p_minus=p_minus, dynamic=True))
    rf = WALL_RF if theta is None else dataclasses.replace(
        WALL_RF, parameters={"theta_plus": theta[0], "theta_minus": theta[1]})
    return _config(task, seed, "rbf", episodes or SEED000_EPISODES, steps, arena, 0.5, rbf=rbf,
                   wall=WallConfig(steps_per_episode=steps, reward=rf),
                   upa=UPAConfig(p_plus=targets[0], p_minus=targets[1],
                                 dynamic=arm == "dynamic_upa"))


def _rule(task: str, arm: str, seed: int) -> Callable[[np.ndarray], np.ndarray]:
    """The policy of a rule arm: ``random`` (uniform turns of ``seed``'s own stream) or
    ``hand_rule``."""
    rng = generator(seed, "explore", 0)  # the arm trains nothing: no other use of it
    rule = freest if task == "obstacle" else right_wall_follower

    def act(s: np.ndarray) -> np.ndarray:
        return rng.uniform(-1.0, 1.0, 1) if arm == "random" else np.array([rule(s)])
    return act


def arm_run(task: str, arm: str, seed: int, test_moves: int, steps_per_episode: int,
             reflexes: bool, out: Path | None, curve: bool,
             targets: tuple[float, float] = (0.4, 0.2),
             theta: tuple[float, float] | None = None, episodes: int | None = None) -> dict:
    """One run of ``arm`` on ``task`` ("obstacle" or "wall") with ``seed``: trained (a learning
    arm), then tested greedily in the task's test arena; the row of the experiment's JSON."""
    test_driver = (f"sim://constrained?seed={seed}" if task == "obstacle"
                   else f"sim://{WALL_TEST_SCENARIO}?seed={seed}")
    s6: list[float] = []
    ds6: list[float] = []

    def watch(info: dict) -> None:
        if task == "wall":
            s6.append(info["right"])
            ds6.append(info["dright"])

    row: dict[str, Any] = {"seed": seed}
    if arm in ("hand_rule", "random"):
        config = RunConfig(run=RunSpec(task=task, seed=seed), obstacle=ObstacleConfig(
            steps_per_episode=steps_per_episode), wall=WallConfig(
            steps_per_episode=steps_per_episode))
        act = _rule(task, arm, seed)
    else:
        config = _learning_config(task, arm, seed, steps_per_episode, reflexes, targets, theta,
                                  episodes)
        trained = _train(config, out, CURVE_MOVES if curve else ())
        row.update(trained["row"])
        act = trained["policy"].greedy
        if curve:
            moves = sorted(trained["curve"])
            counts = [greedy_test(trained["curve"][m].greedy, config, test_driver,
                                  test_moves).begun for m in moves]
            moves.append(row["training_moves"])
            counts.append(-1)  # the final test's, below
            row["curve"] = {"training_moves": moves, "test_collisions": counts}
    test = greedy_test(act, config, test_driver, test_moves, watch)
    row.update(test_collisions=test.begun, moves_in_contact=test.moves_in_contact,
               distance_m=round(test.distance_m, 4), test_moves=test.moves)
    if "curve" in row:
        row["curve"]["test_collisions"][-1] = test.begun
        row["moves_to_criterion"] = moves_to_criterion(*row["curve"].values())
    if task == "wall":
        row.update(test_min_s6=float(np.min(s6)), test_mean_abs_ds6=float(np.mean(ds6)),
                   acceptable=acceptable(test.begun, s6, ds6))
    return row


def _arms(task: str, arms: Sequence[str] | None, preset: str) -> list[str]:
    chosen = list(arms) if arms else list(PRESETS[preset][task])
    return (["hand_rule"] if "hand_rule" not in chosen else []) + chosen


def _sweep(name: str, task: str, arms: Sequence[str], runs: int, seed: int, out: Path | None,
           executor: Executor | None, state: Path | None, force: bool,
           describe: Callable[[str, Any], str], **kwargs: Any) -> dict[str, list[dict]]:
    """Every (arm, seed) run of an experiment; its rows per arm, in seed order."""
    jobs = [Job(f"{a}/seed{seed + k}", arm_run, dict(
                task=task, arm=a, seed=seed + k,
                out=out / f"{a}-seed{seed + k}" if out and a not in ("hand_rule", "random")
                else None, **kwargs))
            for a in arms for k in range(runs)]
    with executor or LocalExecutor(1) as ex:
        rows = run_jobs(jobs, ex, state=state, arguments={"experiment": name, **kwargs},
                        force=force, label=name, describe=describe)
    return {a: [rows[f"{a}/seed{seed + k}"] for k in range(runs)] for a in arms}


def _table(rows: list[dict], runs: int) -> dict:
    """An arm's JSON object: the per-run lists and every run's details."""
    table: dict[str, Any] = {"runs": runs}
    for key in ("test_collisions", "moves_in_contact", "distance_m"):
        table[key] = [r[key] for r in rows]
    c = table["test_collisions"]
    table.update(zero_runs=sum(x == 0 for x in c), median=float(np.median(c)), max=max(c))
    if "moves_to_criterion" in rows[0]:
        table["moves_to_criterion"] = [r["moves_to_criterion"] for r in rows]
        table["curve"] = {"training_moves": rows[0]["curve"]["training_moves"],
                          "test_collisions": [r["curve"]["test_collisions"] for r in rows]}
    table["details"] = rows
    return table


def obstacle_avoidance(*, runs: int, seed: int, arms: Sequence[str] | None = None,
                       preset: str = "default", test_moves: int = 1000,
                       steps_per_episode: int = STEPS_PER_EPISODE, out: Path | None = None,
                       reflexes: bool = False, curve: bool = True,
                       episodes: int | None = None, executor: Executor | None = None,
                       state: Path | None = None, force: bool = False) -> dict:
    """One object per arm (:data:`OBSTACLE_ARMS`; ``hand_rule`` always), each with per-run
    ``test_collisions`` (contacts begun over ``test_moves`` greedy moves in ``constrained``),
    ``moves_in_contact``, ``distance_m`` (m), and for learning arms the curve over training moves.

    Args:
        runs: runs per arm, with seeds ``seed``, ``seed + 1``, ...
        arms: which arms (default: the ``preset``'s, of :data:`PRESETS`).
        test_moves, steps_per_episode: greedy test moves, moves per episode.
        out: a folder to keep every learning run's run directory in (None: none kept).
        reflexes: train the seed's RBF arms with its learning reflexes.
        curve: test each learning arm's policy at :data:`CURVE_MOVES` too.
        episodes: training episodes of every learning arm (None: each arm's own).
        executor: where the runs run (default: one after the other in this process).
        state, force: the sweep's state file, and whether to start over
            (:func:`~robotctl.sweeps.runner.run_jobs`).
    """
    def describe(key: str, row: dict) -> str:
        return (f"{key}: {row['test_collisions']} contacts, {row['moves_in_contact']} moves in "
                f"contact, {row['distance_m']:.2f} m")

    chosen = _arms("obstacle", arms, preset)
    rows = _sweep("obstacle-avoidance", "obstacle", chosen, runs, seed, out, executor, state,
                  force, describe, test_moves=test_moves, steps_per_episode=steps_per_episode,
                  reflexes=reflexes, curve=curve, episodes=episodes)
    result: dict[str, Any] = {"test_arena": "constrained", "criterion": CRITERION}
    for arm in chosen:
        result[arm] = _table(rows[arm], runs)
        if arm in SEED000_OBSTACLE:
            result[arm].update(p_plus=SEED000_OBSTACLE[arm][1], p_minus=SEED000_OBSTACLE[arm][2])
    return result


def wall_following(*, runs: int, seed: int, arms: Sequence[str] | None = None,
                   preset: str = "default", test_moves: int = WALL_ACCEPTANCE["test_moves"],
                   steps_per_episode: int = STEPS_PER_EPISODE, out: Path | None = None,
                   reflexes: bool = False, targets: tuple[float, float] = (0.4, 0.2),
                   theta: tuple[float, float] | None = None, curve: bool = False,
                   episodes: int | None = None, executor: Executor | None = None,
                   state: Path | None = None, force: bool = False) -> dict:
    """One object per arm (:data:`WALL_ARMS`; ``hand_rule`` always), each ``{"runs",
    "acceptable", ...}`` under :data:`WALL_ACCEPTANCE` (written into the result);
    ``targets``: Dynamic-UPA's p+ and p-; ``theta``: the seed arms' initial (theta+, theta-)
    (default the seed's 0.3, 0.05); the other arguments as :func:`obstacle_avoidance`'s."""
    def describe(key: str, row: dict) -> str:
        return (f"{key}: acceptable {row['acceptable']} (contacts {row['test_collisions']}, "
                f"min s6 {row['test_min_s6']:.3f}, mean |ds6| {row['test_mean_abs_ds6']:.3f})")

    chosen = _arms("wall", arms, preset)
    rows = _sweep("wall-following", "wall", chosen, runs, seed, out, executor, state, force,
                  describe, test_moves=test_moves, steps_per_episode=steps_per_episode,
                  reflexes=reflexes, curve=curve, targets=tuple(targets),
                  theta=tuple(theta) if theta else None, episodes=episodes)
    result: dict[str, Any] = {"test_arena": WALL_TEST_SCENARIO, "acceptance": WALL_ACCEPTANCE}
    for arm in chosen:
        result[arm] = {**_table(rows[arm], runs),
                       "acceptable": sum(r["acceptable"] for r in rows[arm])}
        if arm == "dynamic_upa":
            result[arm].update(p_plus=targets[0], p_minus=targets[1])
    return result
