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

In "epsilon" mode ``epsilon`` fades by default: with ``decay_episodes`` > 0 it falls linearly
from ``epsilon`` in episode 0 to ``epsilon_min`` in episode ``decay_episodes`` and stays there
(seeds 001/002's schedule 0.90, 0.84, ..., 0.06 is epsilon 0.9, epsilon_min 0.06, 14 episodes).
The default, 0.5 to 0.05 over 20 episodes, stops acting at random once the learner has had time
to become sure; ``decay_episodes = 0`` keeps epsilon fixed (the seed's constant epsilon).

A random action is Gaussian around the greedy action (``sigma`` per component, clipped to
[-1, 1]), or uniform over [-1, 1]^d when ``sigma`` is 0. All randomness comes from the caller's
generator (one uniform per call, plus the random action when there is one; nothing in "none"
mode), so a seeded run replays exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from robotctl.checks import finite, require
from robotctl.errors import ConfigError
from robotctl.learners.base import Policy

EXPLORE_MODES = ("epsilon", "adaptive", "none")


@dataclass(frozen=True)
class ExploreConfig:
    """How to explore (defaults tuned with wire fitting on the centre-task twin)."""

    mode: str = "epsilon"
    """"epsilon", "adaptive" (wire spread, wire-fitting only) or "none"."""
    epsilon: float = 0.5
    """Probability of a random action in "epsilon" mode, in [0, 1] (in episode 0 if it decays)."""
    epsilon_min: float = 0.05
    """Where a decaying epsilon ends, in [0, epsilon]."""
    decay_episodes: int = 20
    """Episodes over which epsilon falls linearly to ``epsilon_min``, >= 0; 0 keeps it fixed."""
    sigma: float = 0.2
    """Standard deviation of a random action around the greedy one, per component in action
    units; 0 draws random actions uniformly over [-1, 1]^d instead."""
    temperature: float = 1.5
    """``T`` of the adaptive rule p = exp(-S / T), > 0, in action units like the spread S."""

    def __post_init__(self) -> None:
        checks = [
            ("mode", self.mode in EXPLORE_MODES, f"one of {EXPLORE_MODES}"),
            ("epsilon", 0 <= self.epsilon <= 1, "in [0, 1]"),
            ("epsilon_min", 0 <= self.epsilon_min <= 1 and (
                self.decay_episodes == 0 or self.epsilon_min <= self.epsilon),
             "in [0, epsilon] (it is where a decaying epsilon ends)"),
            ("decay_episodes", self.decay_episodes >= 0, "an integer >= 0"),
            ("sigma", finite(self.sigma) and self.sigma >= 0, "a number >= 0"),
            ("temperature", finite(self.temperature) and self.temperature > 0, "a number > 0"),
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
    """What :meth:`Explorer.decide` chose: the action, the probability ``p`` that it would be
    random, and whether it was (``random``; False: the greedy action)."""

    action: np.ndarray
    p: float
    random: bool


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
        return cfg.epsilon + fraction * (cfg.epsilon_min - cfg.epsilon)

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
            return Choice(rng.uniform(-1.0, 1.0, greedy.shape), p, True)
        return Choice(np.clip(greedy + cfg.sigma * rng.standard_normal(greedy.shape), -1.0, 1.0),
                      p, True)


def make_explorer(config: ExploreConfig | None = None, *, learner: str | None = None) -> Explorer:
    """An explorer for ``config`` (``None``: the defaults).

    Args:
        config: the exploration settings.
        learner: the learner's name, if known: "adaptive" with anything but "wirefit" is then
            rejected here, at start-up, instead of at the first :meth:`Explorer.choose`.

    Raises:
        ConfigError: "adaptive" mode with a learner that has no wires.
    """
    config = config if config is not None else ExploreConfig()
    if config.mode == "adaptive" and learner is not None and learner != "wirefit":
        raise ConfigError(f"explore.mode: 'adaptive' needs the wirefit learner, got {learner!r}")
    return Explorer(config)
