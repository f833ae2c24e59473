"""Seed 000's bound-avoidance experiment (sec. 4.3): a two-joint planar arm learns to keep off its
joint limits with the RF whose parameters the analytic method computed before learning.

* **RF** (:data:`ARM_RF`): on the distance to the nearest joint limit after a move, ``bound``
  (rad, the minimum of the four bound distances of :class:`~sim_backend.arm.PlanarArm`): -1 if
  ``bound < theta_minus``, +1 if ``bound > theta_plus``, 0 otherwise.
* **Parameters** (:func:`analytic_parameters`): in the hot region of width ``a`` random
  exploration puts the nearest limit uniformly in ``[0, a]`` rad, so each list's count is linear
  in its parameter; a = 0.3, p+ = p- = 1/3 gives the seed's theta- = 0.1, theta+ = 0.2.
* **Training** (:func:`arm_bounds`): ``moves`` moves in trials of :data:`TRIAL_MOVES`, each from
  a configuration uniform over the limits (sec. 4.4's trials; sec. 4.3 gives none). The state is
  the joint angles (the encoders, rad); the action, in [-1, 1] per joint, is a displacement of
  up to :data:`MAX_STEP` rad per joint: the growing RBF network's greedy action plus uniform noise
  whose amplitude falls linearly from :data:`NOISE` to 0 over the moves. A move that would pass a
  limit stops there: an *overbound*. Only moves that start in the hot region are learned from,
  as in the seed, with the arm chapter's constants (:data:`ARM_RBF`).
* **Test**: ``test_moves`` greedy moves (no noise, no learning) in trials from starts of their
  own random stream, against the **baseline** of uniform random actions from the same starts.

Every draw comes from :mod:`robotctl.common.seeding` streams of the run's seed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from robotctl.common.seeding import generator
from robotctl.learners.base import Experience
from robotctl.learners.rbf import RBFConfig, RBFLearner
from robotctl.reward.expression import EstimatorSpec, RewardConfig, compile_reward
from robotctl.reward.tuning import analytic_threshold, uniform_line
from robotctl.sweeps.executors import Executor, LocalExecutor
from robotctl.sweeps.runner import Job, run_jobs
from sim_backend.arm import PlanarArm

ARM_RF = RewardConfig(
    positive="bound > theta_plus", negative="bound < theta_minus",
    estimators={"bound": EstimatorSpec("bounds", kind="minimum")},
    parameters={"theta_plus": 0.2, "theta_minus": 0.1},
)
"""The arm's RF over the sensor ``bounds`` (:meth:`PlanarArm.bound_distances`, rad); its
parameters are the seed's values, which :func:`arm_bounds` recomputes analytically."""
ARM_RBF = RBFConfig(eta_a=0.1, eta_s=0.01, eta_q=0.3, sigma=0.5, gamma=0.5)
"""The arm chapter's constants (eta = 0.01 is the situation rate; accept is not given there)."""
HOT_REGION = 0.3
"""``a``: the hot region is where the nearest limit is at most this far, rad."""
MAX_STEP = 0.15
"""Joint displacement of a move at action +-1, rad (the seed gives none)."""
NOISE = 1.0
"""Initial amplitude of the uniform exploration noise added to each action component."""
TRIAL_MOVES = 100
"""Moves from one random start (training and test)."""
ANALYTIC_STEPS = 1000
"""Exploration steps the analytic counts are written over (theta does not depend on it)."""


def analytic_parameters(a: float = HOT_REGION, p_plus: float = 1 / 3,
                        p_minus: float = 1 / 3) -> tuple[float, float]:
    """``(theta_plus, theta_minus)``, rad, for :data:`ARM_RF` when the nearest limit is uniform
    over ``[0, a]`` rad: the seed's linear case (``a`` > 0, proportions in [0, 1])."""
    f = compile_reward(ARM_RF)
    theta_plus = analytic_threshold(
        *uniform_line(0.0, a, f.direction("theta_plus"), ANALYTIC_STEPS), p_plus, ANALYTIC_STEPS)
    theta_minus = analytic_threshold(
        *uniform_line(0.0, a, f.direction("theta_minus"), ANALYTIC_STEPS), p_minus,
        ANALYTIC_STEPS)
    return theta_plus, theta_minus


@dataclass
class Phase:
    """One phase's moves: per move whether it hit a limit and the distance to the nearest limit
    after it (rad); their displacement (rad, Euclidean over both joints, summed)."""

    hits: list[bool] = field(default_factory=list)
    distance: list[float] = field(default_factory=list)
    displacement: float = 0.0

    def move(self, arm: PlanarArm, dq: np.ndarray) -> None:
        """Move ``arm`` by ``dq`` (rad) and record the move."""
        before = arm.q.copy()
        self.hits.append(arm.move(dq))
        self.distance.append(float(arm.bound_distances().min()))
        self.displacement += float(np.linalg.norm(arm.q - before))

    def to_json(self) -> dict:
        """``{"moves", "overbounds", "hot_region_fraction", "mean_displacement_rad"}``: the hot
        region fraction counts the moves after which the arm is in the hot region."""
        n = max(1, len(self.hits))
        return {"moves": len(self.hits), "overbounds": sum(self.hits),
                "hot_region_fraction": sum(d <= HOT_REGION for d in self.distance) / n,
                "mean_displacement_rad": self.displacement / n}


def _trials(moves: int) -> list[int]:
    """Moves per trial: :data:`TRIAL_MOVES` each, the last one shorter."""
    return [min(TRIAL_MOVES, moves - k) for k in range(0, moves, TRIAL_MOVES)]


def _test(seed: int, moves: int,
          act: Callable[[np.ndarray, np.random.Generator], np.ndarray]) -> Phase:
    """``moves`` moves of ``act(q, rng)`` (an action in [-1, 1] per joint) from the evaluation
    stream's starts; ``rng`` is the trial's own stream for a random policy."""
    arm, phase = PlanarArm(), Phase()
    for trial, n in enumerate(_trials(moves)):
        arm.place(arm.random_configuration(generator(seed, "evaluation", trial)))
        rng = generator(seed, "evaluation", trial, 1)
        for _ in range(n):
            phase.move(arm, MAX_STEP * act(arm.q.copy(), rng))
    return phase


def arm_bounds(*, seed: int, moves: int = 2000, test_moves: int = 1000) -> dict:
    """Train on ``moves`` moves, then test ``test_moves`` greedy and random moves (see the
    module docstring); the JSON result, with the training's curves per move."""
    theta_plus, theta_minus = analytic_parameters()
    rf = compile_reward(ARM_RF)
    rf.set(theta_plus=theta_plus, theta_minus=theta_minus)
    learner, arm, train = RBFLearner(2, 2, ARM_RBF, seed), PlanarArm(), Phase()
    rewards: list[float | None] = []  # None: a move outside the hot region, not learned
    units: list[int] = []
    for trial, n in enumerate(_trials(moves)):
        arm.place(arm.random_configuration(generator(seed, "starts", trial)))
        noise = generator(seed, "explore", trial)
        for _ in range(n):
            s, hot = arm.q.copy(), arm.in_hot_region(HOT_REGION)
            amplitude = NOISE * (1 - len(units) / moves)
            action = np.clip(learner.snapshot().greedy(s)
                             + noise.uniform(-amplitude, amplitude, 2), -1.0, 1.0)
            train.move(arm, MAX_STEP * action)
            r = rf.reward({"bounds": arm.bound_distances()}) if hot else None
            if r is not None:
                learner.learn(Experience(s, action, r, arm.q.copy()))
            rewards.append(r)
            units.append(learner.units)
    policy = learner.snapshot()
    learned = [r for r in rewards if r is not None]
    return {
        "seed": seed, "a": HOT_REGION, "theta_plus": theta_plus, "theta_minus": theta_minus,
        "max_step_rad": MAX_STEP,
        "training": {**train.to_json(), "learned_moves": len(learned),
                     "rewarded": sum(r > 0 for r in learned),
                     "penalised": sum(r < 0 for r in learned), "units": learner.units},
        "test": _test(seed, test_moves, lambda q, rng: policy.greedy(q)).to_json(),
        "baseline": {"policy": "random",
                     **_test(seed, test_moves, lambda q, rng: rng.uniform(-1, 1, 2)).to_json()},
        "curves": {"overbound": train.hits, "distance": [round(d, 5) for d in train.distance],
                   "reward": rewards, "units": units},
    }


def arm_bounds_runs(*, runs: int, seed: int, moves: int = 2000, test_moves: int = 1000,
                    executor: Executor | None = None, state: Path | None = None,
                    force: bool = False) -> dict:
    """:func:`arm_bounds` for seeds ``seed``, ..., ``seed + runs - 1``, each a job of a
    :mod:`robotctl.sweeps.runner` sweep on ``executor`` (default: in this process), resumable
    from ``state``: the first seed's result, with ``"runs"``, every seed's test figures."""
    jobs = [Job(f"seed{seed + k}", arm_bounds, {"seed": seed + k, "moves": moves,
                                                 "test_moves": test_moves})
            for k in range(runs)]

    def describe(key: str, r: dict) -> str:
        return (f"{key}: greedy {r['test']['overbounds']} overbounds, random "
                f"{r['baseline']['overbounds']}")

    with executor or LocalExecutor(1) as ex:
        done = run_jobs(jobs, ex, state=state, force=force, label="arm-bounds",
                        arguments={"experiment": "arm-bounds", "moves": moves,
                                   "test_moves": test_moves}, describe=describe)
    results = [done[job.key] for job in jobs]
    return {**results[0], "runs": [{"seed": r["seed"], "test": r["test"],
                                    "baseline": r["baseline"],
                                    "training_overbounds": r["training"]["overbounds"],
                                    "units": r["training"]["units"]} for r in results]}
