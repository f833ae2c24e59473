"""Seed 003's parameter test: how well a learner predicts values it has not been trained on.

Per repeat ``r`` (a fresh split and a fresh learner, both drawn from ``(seed, r)`` alone, so it
does not matter which process runs which repeat):

1. the transitions are split at random, 90% training and 10% test (:func:`split`);
2. the training samples are presented to the learner one by one (``learn``);
3. after each presentation (every ``every``-th with ``every`` > 1) the learner predicts the value
   of each test action in its state, ``Q(s, a)`` (``snapshot().values``), and the error is the
   mean absolute difference from the test action's **true value**.

The true value: the learners are trained with discount 0, so the value of an action is its
immediate reward, and the reward of the centre task is a function of the recorded next state
(minus the patch's distance from the image centre; the lost penalty when it left the image):
the recorded reward *is* the value computed from the recorded next state. The seed held the
discount fixed too; with a discount above 0 there would be no true value to compare against.

Error metric: mean absolute error (the seed's "average error"). The **guessing line** of a test
split is the error of the single constant that fits it best, which for the absolute error is the
median of its true values; a learner whose curve lies below it is doing better than guessing.
Curves and guessing lines are averaged over repeats (``curve_var`` is the variance across
repeats, ``ddof=0``); the **crossing** is the first evaluated sample count at which the mean
curve lies below the mean guessing line (its resolution is ``every``).

The tuning objective (:func:`tail_points`) is the error over the last 10% of presentations,
averaged over those presentations and over repeats.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from robotctl.common import seeding
from robotctl.learners import Experience, make_learner
from robotctl.offline.data import Transitions
from robotctl.offline.space import learner_config

TEST_FRACTION = 0.1
TAIL_FRACTION = 0.1


def split(n: int, seed: int, repeat: int) -> tuple[np.ndarray, np.ndarray]:
    """Training and test row indices of repeat ``repeat``: a random 90/10 split of ``n`` rows.

    The training rows come in a random order (the order they are presented in); the test rows
    are sorted. At least one row goes to each side.
    """
    if n < 2:
        raise ValueError(f"split needs at least 2 transitions, got {n}")
    order = seeding.generator(seed, "split", repeat).permutation(n)
    n_test = min(n - 1, max(1, round(TEST_FRACTION * n)))
    return order[n_test:], np.sort(order[:n_test])


def guess_error(targets: np.ndarray) -> float:
    """Error of the best constant guess: mean absolute deviation from the median."""
    return float(np.mean(np.abs(targets - np.median(targets))))


def crossing(points: np.ndarray, curve: np.ndarray, line: float) -> int | None:
    """First entry of ``points`` at which ``curve`` lies strictly below ``line``; None if never."""
    below = np.flatnonzero(np.asarray(curve) < line)
    return int(points[below[0]]) if below.size else None


def curve_points(n_train: int, every: int = 1) -> np.ndarray:
    """Sample counts at which the curve is evaluated: ``every, 2 every, ...`` and the last."""
    if every < 1:
        raise ValueError(f"every must be >= 1, got {every}")
    points = np.arange(every, n_train + 1, every)
    if points.size == 0 or points[-1] != n_train:
        points = np.append(points, n_train)
    return points


def tail_points(n_train: int) -> np.ndarray:
    """The presentations of the last 10% (at least one): where the objective is measured."""
    first = n_train - max(1, math.ceil(TAIL_FRACTION * n_train)) + 1
    return np.arange(first, n_train + 1)


def n_train_of(n: int) -> int:
    """Training rows of a split of ``n`` transitions."""
    return len(split(n, 0, 0)[0])


@dataclass(frozen=True)
class Repeat:
    """One repeat to run: everything a worker process needs (picklable)."""

    data: Transitions
    learner: str
    params: dict[str, Any]
    seed: int
    repeat: int
    points: tuple[int, ...] = field(default=())


@dataclass(frozen=True)
class RepeatResult:
    """Errors at ``Repeat.points`` and the repeat's guessing line."""

    repeat: int
    errors: np.ndarray
    guess: float


def run_repeat(task: Repeat) -> RepeatResult:
    """Present the training samples of one repeat, scoring the test set at ``task.points``."""
    data = task.data
    train, test = split(len(data), task.seed, task.repeat)
    config = learner_config(task.learner, task.params)
    learner = make_learner(task.learner, data.state_dim, data.action_dim, config,
                           seed=seeding.integer(task.seed, "learner", task.repeat))
    targets = data.reward[test]
    test_states, test_actions = data.state[test], data.action[test]
    points = np.asarray(task.points, dtype=np.int64)
    if points.size and (points[0] < 1 or points[-1] > len(train) or np.any(np.diff(points) <= 0)):
        raise ValueError(f"points must increase within 1..{len(train)}")
    errors = np.empty(len(points))
    j = 0
    for k, i in enumerate(train, start=1):
        if j == len(points):
            break
        learner.learn(Experience(data.state[i], data.action[i], float(data.reward[i]),
                                 data.next_state[i], bool(data.done[i])))
        if k == points[j]:
            predicted = learner.snapshot().values(test_states, test_actions)
            errors[j] = float(np.mean(np.abs(predicted - targets)))
            j += 1
    return RepeatResult(task.repeat, errors, guess_error(targets))


def summarise(points: np.ndarray, results: list[RepeatResult]) -> dict[str, Any]:
    """The parameter test's figures from its repeats (see the module docstring)."""
    curves = np.stack([r.errors for r in results])
    guesses = np.array([r.guess for r in results])
    mean, guess = curves.mean(axis=0), float(guesses.mean())
    tail = np.isin(points, tail_points(int(points[-1])))
    return {
        "guess_error": guess,
        "guess_var": float(guesses.var()),
        "samples": [int(p) for p in points],
        "curve_mean": [float(x) for x in mean],
        "curve_var": [float(x) for x in curves.var(axis=0)],
        "crossing_sample": crossing(points, mean, guess),
        "tail_error": float(curves[:, tail].mean()),
    }


def energy(results: list[RepeatResult]) -> float:
    """The tuning objective from repeats scored at :func:`tail_points`: their mean error."""
    return float(np.mean([r.errors.mean() for r in results]))
