"""Exploration: how the controller turns a policy's greedy action into the action it executes.

Modes:

* ``"epsilon"``: with probability ``epsilon`` a random action, otherwise the greedy one.
* ``"adaptive"`` (seed eq. 28, for wire-fitting policies): a random action with probability
  ``p = exp(-S / temperature)``, where ``S`` is the spread of the wires: the mean Euclidean
  distance of the other wires' actions to the best wire's action. Eq. 28 sums the distances, so
  its ``T`` would have to grow with the number of wires; the mean keeps ``temperature`` independent
  of ``n``. The printed eq. 28 has no minus sign; with it ``p`` falls as the wires spread, which is
  what the seed describes. With one wire ``S = 0`` and every action is random.
* ``"none"``: always greedy.
* ``"supervised"`` (seeds 001/002, discrete tasks with the tabular learner): with probability
  ``p_supervisor`` the supervisor table's action for the state
  (:mod:`robotctl.supervised.supervisor`), otherwise epsilon-greedy as in "epsilon" mode, a random
  action being uniform over the actions the state allows. Masking applies to every source: the
  greedy action is the best allowed one, and a supervisor suggestion the state masks (a hand-edited
  table) is not executed: the step falls through to epsilon-greedy, as if the supervisor had not
  acted. The learner learns from every executed action whichever source chose it (off-policy).

In "epsilon" mode ``epsilon`` fades by default: with ``decay_episodes`` > 0 it falls linearly
from ``epsilon`` in episode 0 to ``epsilon_min`` in episode ``decay_episodes`` and stays there
(seeds 001/002's schedule 0.90, 0.84, ..., 0.06 is epsilon 0.9, epsilon_min 0.06, 14 episodes).
The default, 0.5 to 0.05 over 20 episodes (``epsilon_min`` unset: a tenth of ``epsilon``), stops
acting at random once the learner has had time to become sure; ``decay_episodes = 0`` keeps
epsilon fixed (the seed's constant epsilon).

A random action is Gaussian around the greedy action (``sigma`` per component, clipped to
[-1, 1]), or uniform over [-1, 1]^d when ``sigma`` is 0. All randomness comes from the caller's
generator (one uniform per call, plus the random action when there is one; nothing in "none"
mode), so a seeded run replays exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple, Protocol

import numpy as np

from robotctl.common.checks import (
    MAX_EPISODES,
    count,
    finite,
    require,
)
from robotctl.errors import ConfigError
from robotctl.learners.base import Policy
from robotctl.supervised.actions import action_vector
from robotctl.supervised.supervisor import SupervisorTable

if TYPE_CHECKING:
    from robotctl.tasks.base import Task

EXPLORE_MODES = ("epsilon", "adaptive", "none", "supervised")
SOURCES = ("greedy", "random", "supervisor", "person", "reflex")
"""What chose an action ("person": a person at ``robotctl teleop --learn``; "reflex": a
learning reflex, :mod:`robotctl.loop.reflexes`)."""


@dataclass(frozen=True)
class ExploreConfig:
    """How to explore (defaults tuned with wire fitting on the centre-task twin)."""

    mode: str = "epsilon"
    """"epsilon", "adaptive" (wire spread, wire-fitting only) or "none"."""
    epsilon: float = 0.5
    """Probability of a random action in "epsilon" mode, in [0, 1] (in episode 0 if it decays)."""
    epsilon_min: float | None = None
    """Where a decaying epsilon ends, in [0, epsilon]; None: a tenth of ``epsilon``."""
    decay_episodes: int = 20
    """Episodes over which epsilon falls linearly to ``epsilon_min``, in [0, 10^6]; 0 keeps it
    fixed."""
    sigma: float = 0.2
    """Standard deviation of a random action around the greedy one, per component in action
    units; 0 draws random actions uniformly over [-1, 1]^d instead."""
    temperature: float = 1.5
    """``T`` of the adaptive rule p = exp(-S / T), > 0, in action units like the spread S."""
    p_supervisor: float = 0.5
    """"supervised" mode: probability that the supervisor chooses a step's action, in [0, 1]."""
    supervisor: str = ""
    """"supervised" mode: the supervisor table (JSON, ``robotctl teleop --record``); "" is the
    systematic fill alone."""

    def __post_init__(self) -> None:
        checks = [
            ("mode", self.mode in EXPLORE_MODES, f"one of {EXPLORE_MODES}"),
            ("epsilon", 0 <= self.epsilon <= 1, "in [0, 1]"),
            ("epsilon_min", self.epsilon_min is None or 0 <= self.epsilon_min <= 1 and (
                self.decay_episodes == 0 or self.epsilon_min <= self.epsilon),
             "in [0, epsilon] (it is where a decaying epsilon ends)"),
            ("decay_episodes", count(self.decay_episodes, 0, MAX_EPISODES),
             f"an integer in [0, {MAX_EPISODES}]"),
            ("sigma", finite(self.sigma) and self.sigma >= 0, "a number >= 0"),
            ("temperature", finite(self.temperature) and self.temperature > 0, "a number > 0"),
            ("p_supervisor", 0 <= self.p_supervisor <= 1, "a probability in [0, 1]"),
        ]
        for name, ok, expected in checks:
            require(name, getattr(self, name), ok, expected)


def wire_spread(u: np.ndarray, q: np.ndarray) -> float:
    """Mean Euclidean distance of the wire actions ``u`` (n, d) to the best wire's; 0 if n = 1."""
    if len(q) < 2:
        return 0.0
    best = int(np.argmax(q))
    dist = np.linalg.norm(u - u[best], axis=1)
    return float(dist.sum() / (len(q) - 1))


class Choice(NamedTuple):
    """What :meth:`Explorer.choose` chose: the action, the probability ``p`` that it would be
    random, whether it was (``random``; False: the greedy action), and its ``source`` (one of
    :data:`SOURCES`)."""

    action: np.ndarray
    p: float
    random: bool
    source: str = "greedy"


class Explorer:
    """Chooses the executed action from a policy; see the module docstring for the modes."""

    def __init__(self, config: ExploreConfig) -> None:
        self.config = config

    def epsilon(self, episode: int) -> float:
        """The "epsilon" mode's probability of a random action in ``episode`` (0-based)."""
        cfg = self.config
        if cfg.decay_episodes == 0:
            return cfg.epsilon
        fraction = min(1.0, episode / cfg.decay_episodes)
        end = cfg.epsilon / 10 if cfg.epsilon_min is None else cfg.epsilon_min
        return cfg.epsilon + fraction * (end - cfg.epsilon)

    def choose(
        self, policy: Policy, state: np.ndarray, rng: np.random.Generator, *, episode: int = 0
    ) -> Choice:
        """The action to execute in ``state`` in ``episode`` (0-based), the probability ``p``
        that it would be random, and whether it was.

        Returns:
            a :class:`Choice`: ``action`` shape (action_dim,) in [-1, 1]; ``p`` in [0, 1].

        Raises:
            ConfigError: "adaptive" mode with a policy that has no wires.
        """
        cfg = self.config
        if cfg.mode == "none":
            return Choice(np.array(policy.greedy(state), dtype=float), 0.0, False)
        if cfg.mode == "epsilon":
            greedy, p = np.asarray(policy.greedy(state), dtype=float), self.epsilon(episode)
        else:
            wires = getattr(policy, "wires", None)
            if wires is None:
                raise ConfigError(
                    f"explore.mode: 'adaptive' needs a wire-fitting policy, got a "
                    f"{type(policy).__name__}"
                )
            u, q = wires(state)
            greedy = np.asarray(u[np.argmax(q)], dtype=float)
            p = float(np.exp(-wire_spread(u, q) / cfg.temperature))
        if rng.random() >= p:
            return Choice(greedy.copy(), p, False)
        if cfg.sigma == 0:
            return Choice(rng.uniform(-1.0, 1.0, greedy.shape), p, True, "random")
        return Choice(np.clip(greedy + cfg.sigma * rng.standard_normal(greedy.shape), -1.0, 1.0),
                      p, True, "random")


@dataclass(frozen=True)
class Reviewed:
    """What a person made of a :class:`Choice` before the robot carries it out.

    Attributes:
        action: the action to carry out (the choice's, the person's own, or Stop after a veto).
        source: one of :data:`SOURCES` ("person" when the person chose it).
        vetoed: the action the person vetoed, or None.
        added_reward: reward the person adds to the step's, reward units.
    """

    action: np.ndarray
    source: str
    vetoed: np.ndarray | None = None
    added_reward: float = 0.0


class Review(Protocol):
    """A person between the explorer and the robot (``robotctl teleop --learn``)."""

    def review(self, state: np.ndarray, choice: Choice, *, episode: int, step: int) -> Reviewed:
        """Accept, replace or veto ``choice`` in ``state`` (step ``step`` of ``episode``)."""
        ...


class SupervisedExplorer(Explorer):
    """"supervised" mode (see the module docstring) over a discrete task's actions.

    Args:
        config: p_supervisor and the epsilon schedule.
        supervisor: state code -> suggested action code, shape (n_states,).
        allowed: (n_states, n_actions) bool, the task's action mask.
    """

    def __init__(self, config: ExploreConfig, supervisor: np.ndarray, allowed: np.ndarray) -> None:
        super().__init__(config)
        self.supervisor, self.allowed = supervisor, allowed

    def choose(
        self, policy: Policy, state: np.ndarray, rng: np.random.Generator, *, episode: int = 0
    ) -> Choice:
        s = int(np.asarray(state, dtype=float).reshape(-1)[0])
        allowed = np.flatnonzero(self.allowed[s])
        epsilon = self.epsilon(episode)
        p = (1 - self.config.p_supervisor) * epsilon
        suggested = int(self.supervisor[s])
        if rng.random() < self.config.p_supervisor and suggested in allowed:
            return Choice(action_vector(suggested), p, False, "supervisor")
        if rng.random() < epsilon:
            return Choice(action_vector(int(rng.choice(allowed))), p, True, "random")
        return Choice(np.asarray(policy.greedy(state), dtype=float), p, False, "greedy")


def make_explorer(
    config: ExploreConfig | None = None,
    *,
    learner: str | None = None,
    task: Task | None = None,
) -> Explorer:
    """An explorer for ``config`` (``None``: the defaults).

    Args:
        config: the exploration settings.
        learner: the learner's name, if known: "adaptive" with anything but "wirefit" is then
            rejected here, at start-up, instead of at the first :meth:`Explorer.choose`.
        task: the task; "supervised" mode needs a discrete one (its state layout and mask).

    Raises:
        ConfigError: "adaptive" mode with a learner that has no wires; "supervised" mode
            without the tabular learner and a discrete task; an unreadable supervisor table.
    """
    config = config if config is not None else ExploreConfig()
    if config.mode == "adaptive" and learner is not None and learner != "wirefit":
        raise ConfigError(f"explore.mode: 'adaptive' needs the wirefit learner, got {learner!r}")
    if config.mode == "supervised":
        deds = task.deds if task is not None else None
        if learner != "tabular" or deds is None:
            raise ConfigError("explore.mode: 'supervised' needs the tabular learner and a task "
                              f"with discrete-event states, got {learner!r} and "
                              f"{task.name if task is not None else None!r}")
        table = (SupervisorTable.load(Path(config.supervisor), deds) if config.supervisor
                 else SupervisorTable(deds))
        return SupervisedExplorer(config, table.actions, deds.allowed_table)
    return Explorer(config)
