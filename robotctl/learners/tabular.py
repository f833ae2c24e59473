"""One-step tabular Q-learning over discrete states and actions, with action masks (seeds 001/002).

Not :mod:`robotctl.learners.table` (which rasterises continuous states and actions): here a
state is an integer code (:mod:`robotctl.supervised.deds`) and an action one of a few discrete
moves, the task's action vectors (:func:`robotctl.supervised.actions.action_code`). The update::

    Q(s, a) <- Q(s, a) + alpha (r + gamma max_{a' allowed in s'} Q(s', a') - Q(s, a))

with no max term when the transition is terminal (goal or fail: Q beyond a terminal state is
0). Pairs the mask forbids are not in the table: they hold -inf, so neither the max nor the
greedy choice ever takes them. Allowed entries start at ``q_init``; ties between equal entries
go to a fixed seeded priority.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from robotctl.common.atomic_files import save_npz
from robotctl.common.checks import finite, require
from robotctl.errors import CheckpointError, ConfigError
from robotctl.learners.base import Experience, Learner
from robotctl.supervised.actions import action_code, action_vector


@dataclass(frozen=True)
class TabularConfig:
    """Hyper-parameters of tabular Q (TOML ``[tabular]``; defaults: the seeds')."""

    alpha: float = 0.5
    """Learning rate, in (0, 1] (the seeds study 0.1, 0.5 and 0.9)."""
    gamma: float = 0.9
    """Discount factor, in [0, 1]."""
    q_init: float = 0.0
    """Initial value of every allowed pair, reward units."""

    def __post_init__(self) -> None:
        require("alpha", self.alpha, 0 < self.alpha <= 1, "in (0, 1]")
        require("gamma", self.gamma, 0 <= self.gamma <= 1, "in [0, 1]")
        require("q_init", self.q_init, finite(self.q_init), "a finite number")


class TabularPolicy:
    """A frozen Q table; greedy over the allowed actions only."""

    def __init__(self, table: np.ndarray, priority: np.ndarray) -> None:
        self.table, self._priority = table, priority

    def greedy_code(self, state: int) -> int:
        row = self.table[state]
        return int(np.argmax(np.where(row == row.max(), self._priority[state], -1.0)))

    def greedy(self, state: np.ndarray) -> np.ndarray:
        """The best allowed action's vector in ``state`` (a 1-vector holding the code)."""
        return action_vector(self.greedy_code(_state(state)))

    def q_values(self, state: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Q(state, a) of each action row (M, 1); -inf for a masked one."""
        return self.table[_state(state), [action_code(a) for a in np.atleast_2d(actions)]]

    def values(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Q of each pair (states[i], actions[i]); (M,)."""
        return np.array([self.table[_state(s), action_code(a)]
                         for s, a in zip(np.atleast_2d(states), np.atleast_2d(actions),
                                         strict=True)])


def _state(state: np.ndarray) -> int:
    return int(np.asarray(state, dtype=float).reshape(-1)[0])


class TabularLearner(Learner):
    """Tabular Q over ``allowed.shape`` = (states, actions); see the module docstring.

    Args:
        allowed: (n_states, n_actions) bool, the task's action mask.
        config: hyper-parameters (None: the seeds').
        seed: seeds the tie-breaking priorities.
    """

    kind = "tabular"

    def __init__(self, allowed: np.ndarray, config: TabularConfig | None = None,
                 seed: int = 0) -> None:
        allowed = np.asarray(allowed, dtype=bool)
        if allowed.ndim != 2 or not allowed.any(axis=1).all():
            raise ConfigError(f"tabular: the mask must be (states, actions) with an allowed "
                              f"action in every state, got shape {allowed.shape}")
        self.config = config if config is not None else TabularConfig()
        self.allowed, self.seed = allowed, seed
        self.table = np.where(allowed, self.config.q_init, -np.inf)
        self.priority = np.random.default_rng(seed).random(allowed.shape)

    def learn(self, experience: Experience) -> None:
        """One Q-learning update on the transition's state and action codes."""
        cfg = self.config
        s, a = _state(experience.state), action_code(experience.action)
        if not self.allowed[s, a]:
            return  # a masked action was never carried out: nothing to learn about it
        target = float(experience.reward)
        if not experience.done:
            target += cfg.gamma * self.table[_state(experience.next_state)].max()
        self.table[s, a] += cfg.alpha * (target - self.table[s, a])

    def snapshot(self) -> TabularPolicy:
        return TabularPolicy(self.table.copy(), self.priority)

    def save(self, path: Path, *, extra: dict | None = None) -> None:
        meta = {"config": asdict(self.config), "seed": self.seed}
        save_npz(path, self.kind, {"table": self.table, "allowed": self.allowed,
                                   "priority": self.priority}, meta, extra)

    @classmethod
    def restore(cls, arrays: dict[str, np.ndarray], meta: dict, where: str) -> TabularLearner:
        """Rebuild a learner from :meth:`save` output; ``where`` names the file in errors."""
        try:
            learner = cls(arrays["allowed"], TabularConfig(**meta["config"]), meta["seed"])
            table, priority = arrays["table"], arrays["priority"]
        except (KeyError, TypeError, ValueError) as e:
            raise CheckpointError(f"{where}: bad tabular checkpoint ({e!r})") from e
        if table.shape != learner.table.shape or priority.shape != table.shape:
            raise CheckpointError(f"{where}: table has shape {table.shape}, the mask "
                                  f"{learner.table.shape}")
        learner.table[:] = table
        learner.priority[:] = priority
        return learner
