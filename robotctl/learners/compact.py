"""Q-learning on a compact IR state (issue 20): the Khepera tasks' default learner.

The eight normalised IR readings ``s`` (index 0 the left sensor, 5 the right one, 6-7 the rear)
are reduced to one of a few situations, and a Q-table over those situations and a few turns is
learned by one-step Q-learning, each entry's step a running mean of its first targets::

    Q(x, a) <- Q(x, a) + max(1 / n(x, a), alpha) (r + gamma max_b Q(y, b) - Q(x, a))

(``n(x, a)``: the entry's updates so far; no max term when done).

Features (``CompactConfig.features``):

* ``"freest"`` (obstacle avoidance): the five front directions ``d = (s0, s1, max(s2, s3), s4,
  s5)`` (left to right), a *danger level* of what is ahead, ``max(s1 .. s4)`` (0 below 0.1, 1
  below 0.3, 2 below 0.6, else 3; a wall beside the robot does not block a straight move) and,
  when anything is ahead (level >= 1), the *freest* direction: the argmin of ``d`` each spread
  to ``0.7`` of its neighbours' (a pin between two sensors blocks both), ties to the straighter
  one, and the *busier side* (left when ``s0 + s1 >= s4 + s5``): with the centre freest, which
  way a turn would run into something. 3 x 5 x 2 situations, and three of level 0 (clear
  ahead): nothing beside either (``s0``, ``s5`` below 0.1), something on the left, on the right.
* ``"right_wall"`` (right-wall following): the front ``max(s2, s3, 0.8 s1, 0.8 s4)`` in 4 levels
  (0.15, 0.3, 0.6), the right sensor ``s5`` in 8 bands (0.05, 0.15, ..., 0.65) and the
  right-front one ``s4`` in 3 (0.1, 0.3): 96 situations.

What it adds to plain Q-learning (BENCHMARKS.md, "Khepera", says what each did): optimistic
initial values (``q_init`` above any return, so the explorer's greedy moves try every turn of a
situation before one is trusted); for ``"freest"``, every experience also learned mirrored
left-right (the situation mirrored, the turn negated: the ring and the task are symmetric, so
each move teaches two); the rare contacts replayed (the last ``replay_contacts`` penalised
transitions are learned again at every step, so a situation that bumped keeps its lesson among
the thousands of free moves); the running-mean step (``alpha`` small: the situations alias many
geometries, and a constant large step let the last few samples decide between two turns);
optional potential-based shaping (:func:`potential`).

The greedy action is the best of the turns tried in the situation (an untried entry's optimism
is for exploring, not for acting on), ties to the turn nearest :func:`preferred`'s (towards the
freest direction), then the straighter, then the left one: deterministic, never random
(exploration is the explorer's).
"""

from __future__ import annotations

from collections import deque
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from robotctl.common.atomic_files import save_npz
from robotctl.common.checks import count, finite, require, within
from robotctl.errors import CheckpointError, ConfigError
from robotctl.learners.base import Experience, Learner, check_dims

FEATURES = ("freest", "right_wall")
DANGER = (0.1, 0.3, 0.6)
"""Thresholds of the ``"freest"`` danger level over the nearest front reading."""
DIRECTIONS = np.array([1.0, 0.5, 0.0, -0.5, -1.0])
"""The turn (action) towards each of the five front directions, left to right."""
_FRONT, _RIGHT, _RIGHT_FRONT = (0.15, 0.3, 0.6), (0.05, 0.15, 0.25, 0.35, 0.45, 0.55, 0.65), \
    (0.1, 0.3)
SITUATIONS = {"freest": 3 + 3 * 5 * 2, "right_wall": 4 * 8 * 3}
"""How many situations each feature set has."""


def front_directions(s: np.ndarray) -> np.ndarray:
    """The readings of the five front directions, left to right: ``(s0, s1, max(s2, s3), s4,
    s5)``."""
    return np.array([s[0], s[1], max(s[2], s[3]), s[4], s[5]], dtype=float)


def danger(s: np.ndarray) -> float:
    """What is ahead: the largest of the readings s1 .. s4 (the two diagonals and the front
    pair)."""
    return float(np.max(np.asarray(s, dtype=float)[1:5]))


def freest_direction(s: np.ndarray) -> int:
    """Index (0 left .. 4 right) of the least-read front direction, each spread to 0.7 of its
    neighbours' reading, ties to the straighter one."""
    d = front_directions(s)
    spread = np.maximum(d, 0.7 * np.maximum(np.r_[d[1:], 0.0], np.r_[0.0, d[:-1]]))
    return int(np.argmin(spread + 0.01 * np.abs(DIRECTIONS)))


def situation(features: str, s: np.ndarray) -> int:
    """The situation index of readings ``s`` (8 values in [0, 1]) under ``features``."""
    s = np.asarray(s, dtype=float)
    if features == "freest":
        level = int(np.searchsorted(DANGER, danger(s), side="right"))
        if not level:  # clear ahead; a side sensor at 0.1 or more: which
            return 0 if max(s[0], s[5]) < DANGER[0] else 1 + int(s[0] < s[5])
        return 3 + ((level - 1) * 5 + freest_direction(s)) * 2 + int(s[0] + s[1] < s[4] + s[5])
    front = int(np.searchsorted(_FRONT, max(s[2], s[3], 0.8 * s[1], 0.8 * s[4]), side="right"))
    right = int(np.searchsorted(_RIGHT, s[5], side="right"))
    right_front = int(np.searchsorted(_RIGHT_FRONT, s[4], side="right"))
    return (front * 8 + right) * 3 + right_front


def preferred(features: str, s: np.ndarray) -> float:
    """The turn a tie goes to: ``"freest"``, towards the freest direction when something is
    ahead (else straight on); ``"right_wall"``, straight on."""
    if features == "freest" and danger(s) >= DANGER[0]:
        return float(DIRECTIONS[freest_direction(s)])
    return 0.0


def potential(features: str, s: np.ndarray) -> float:
    """The shaping potential ``phi`` of readings ``s``: ``"freest"``, minus the nearest of the
    six front readings (clearance is good); ``"right_wall"``, minus the right sensor's distance
    from 0.4 (a hand follower's set point)."""
    s = np.asarray(s, dtype=float)
    return -float(s[:6].max()) if features == "freest" else -abs(float(s[5]) - 0.4)


def _mirrored(x: int) -> int:
    """The ``"freest"`` situation seen in a mirror: the freest direction and the busier side
    swapped left-right (level 0 is its own mirror)."""
    if x < 3:
        return (0, 2, 1)[x]
    rest, right = divmod(x - 3, 2)
    level, k = divmod(rest, 5)
    return 3 + (level * 5 + 4 - k) * 2 + 1 - right


@dataclass(frozen=True)
class CompactConfig:
    """Hyper-parameters of the compact-state Q-table (TOML table ``[compact]``)."""

    features: str = "freest"
    """The situations: "freest" (obstacle avoidance) or "right_wall" (wall following)."""
    turns: tuple[float, ...] = (1.0, 0.5, 0.0, -0.5, -1.0)
    """The actions, in [-1, 1] (the task's turn; positive: left); symmetric about 0 for
    ``mirror``."""
    alpha: float = 0.01
    """The learning rate's floor, in (0, 1]: an entry's n-th update steps ``max(1 / n,
    alpha)`` (a running mean of its first ``1 / alpha`` targets, then a moving one)."""
    gamma: float = 0.7
    """Discount factor, in [0, 1)."""
    q_init: float = 4.0
    """Initial value of every entry, reward units: optimistic above the best return 1 / (1 -
    gamma) of a +1-per-move task."""
    mirror: bool = True
    """Also learn each experience mirrored left-right ("freest" only)."""
    shaping: float = 0.0
    """Weight ``beta`` of the potential-based shaping ``beta (gamma phi(s') - phi(s))`` added to
    every reward, >= 0 (:func:`potential`; it leaves the optimal policy unchanged)."""
    replay_contacts: int = 16
    """Penalised transitions kept and learned again at every step, >= 0."""

    def __post_init__(self) -> None:
        require("features", self.features, self.features in FEATURES,
                f"one of {', '.join(FEATURES)}")
        require("turns", self.turns, len(self.turns) >= 2 and all(
            finite(t) and -1 <= t <= 1 for t in self.turns), "at least two turns in [-1, 1]")
        if self.mirror and self.features == "freest" and sorted(self.turns) != sorted(
                -t for t in self.turns):
            raise ConfigError(f"turns: expected turns symmetric about 0 for mirror, got "
                              f"{list(self.turns)}")
        require("alpha", self.alpha, 0 < self.alpha <= 1, "in (0, 1]")
        require("gamma", self.gamma, 0 <= self.gamma < 1, "in [0, 1)")
        require("q_init", self.q_init, within(self.q_init, -1e6, 1e6),
                "a number in [-1e6, 1e6]")
        require("shaping", self.shaping, within(self.shaping, 0.0, 1e3), "a number in [0, 1000]")
        require("replay_contacts", self.replay_contacts, count(self.replay_contacts, 0, 10_000),
                "an integer in [0, 10000]")


class CompactPolicy:
    """A frozen copy of the table; see the module docstring for the greedy action."""

    def __init__(self, table: np.ndarray, visits: np.ndarray, config: CompactConfig) -> None:
        self.table, self.visits, self.config = table, visits, config
        self._turns = np.asarray(config.turns, dtype=float)

    def _turn(self, action: np.ndarray) -> np.ndarray:
        a = np.asarray(action, dtype=float).reshape(-1, 1)[:, :1]
        return np.argmin(np.abs(a - self._turns), axis=1)

    def greedy(self, state: np.ndarray) -> np.ndarray:
        """The best of the turns tried in the situation of ``state``, shape (1,) (an entry never
        learned is unknown, not good: its optimism is for exploring); ties, and a situation
        with nothing tried, to the turn nearest :func:`preferred`'s, then the straighter, then
        the left one."""
        x = situation(self.config.features, state)
        row = np.where(self.visits[x] > 0, self.table[x], -np.inf)
        best = np.flatnonzero(row >= row.max())
        t = self._turns[best]
        order = np.lexsort((-t, np.abs(t), np.abs(t - preferred(self.config.features, state))))
        return np.array([t[order[0]]])

    def q_values(self, state: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """The entry of the turn nearest each row of ``actions`` (M, 1); (M,)."""
        return self.table[situation(self.config.features, state), self._turn(actions)]

    def values(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """The entry of each pair of rows; (M,)."""
        xs = [situation(self.config.features, s) for s in np.asarray(states, float)]
        return self.table[xs, self._turn(actions)]


class CompactLearner(Learner):
    """Q-learning on :func:`situation` s and :attr:`CompactConfig.turns`.

    Args:
        state_dim: 8 (the Khepera ring's readings).
        action_dim: 1 (the steering task's turn).
        config: hyper-parameters; ``None`` uses the defaults ("freest").
        seed: kept for the learner interface; the table draws nothing.
    """

    kind = "compact"

    def __init__(self, state_dim: int, action_dim: int, config: CompactConfig | None = None,
                 seed: int = 0) -> None:
        check_dims("compact", state_dim, action_dim)
        if state_dim != 8 or action_dim != 1:
            raise ConfigError(f"learner 'compact': expected the Khepera steering tasks' 8 IR "
                              f"readings and one turn, got state_dim {state_dim} and "
                              f"action_dim {action_dim}")
        self.config = cfg = config if config is not None else CompactConfig()
        self.state_dim, self.action_dim, self.seed = state_dim, action_dim, seed
        self.table = np.full((SITUATIONS[cfg.features], len(cfg.turns)), float(cfg.q_init))
        self.visits = np.zeros(self.table.shape, dtype=np.int64)
        self._policy = CompactPolicy(self.table, self.visits, cfg)
        self._mirror_turn = np.array([int(np.argmin(np.abs(np.asarray(cfg.turns) + t)))
                                      for t in cfg.turns])
        self._contacts: deque[tuple[int, int, float, int, bool]] = deque(
            maxlen=max(1, cfg.replay_contacts))

    def _step(self, x: int, a: int, target: float) -> None:
        self.visits[x, a] += 1
        rate = max(1.0 / self.visits[x, a], self.config.alpha)
        self.table[x, a] += rate * (target - self.table[x, a])

    def _update(self, x: int, a: int, r: float, y: int, done: bool) -> None:
        cfg = self.config
        self._step(x, a, r if done else r + cfg.gamma * self.table[y].max())
        if cfg.mirror and cfg.features == "freest":
            target = r if done else r + cfg.gamma * self.table[_mirrored(y)].max()
            self._step(_mirrored(x), self._mirror_turn[a], target)

    def learn(self, experience: Experience) -> None:
        """The update on the transition (and its mirror image), then the contacts' replay."""
        f = self.config.features
        x, y = situation(f, experience.state), situation(f, experience.next_state)
        a = int(self._policy._turn(experience.action)[0])
        r, done = float(experience.reward), bool(experience.done)
        penalised = r < 0
        if self.config.shaping:
            next_phi = 0.0 if done else potential(f, experience.next_state)
            r += self.config.shaping * (self.config.gamma * next_phi
                                        - potential(f, experience.state))
        self._update(x, a, r, y, done)
        if self.config.replay_contacts and penalised:
            self._contacts.append((x, a, r, y, done))
        if self.config.replay_contacts:
            for transition in self._contacts:
                self._update(*transition)

    def snapshot(self) -> CompactPolicy:
        """An independent frozen copy of the table."""
        return CompactPolicy(self.table.copy(), self.visits.copy(), self.config)

    def save(self, path: Path, *, extra: dict | None = None) -> None:
        """Checkpoint the table, its visit counts and the contacts kept for replay."""
        meta = {"config": asdict(self.config), "state_dim": self.state_dim,
                "action_dim": self.action_dim, "seed": self.seed}
        contacts = np.array(list(self._contacts), dtype=float).reshape(-1, 5)
        save_npz(path, self.kind, {"table": self.table, "visits": self.visits,
                                   "contacts": contacts}, meta, extra)

    @classmethod
    def restore(cls, arrays: dict[str, np.ndarray], meta: dict, where: str) -> CompactLearner:
        """Rebuild a learner from :meth:`save` output; ``where`` names the file in errors."""
        try:
            c = dict(meta["config"])
            c["turns"] = tuple(c["turns"])
            learner = cls(meta["state_dim"], meta["action_dim"], CompactConfig(**c), meta["seed"])
            table, visits, contacts = arrays["table"], arrays["visits"], arrays["contacts"]
        except (KeyError, TypeError, ValueError, ConfigError) as e:
            raise CheckpointError(f"{where}: bad compact checkpoint ({e!r})") from e
        if table.shape != learner.table.shape or visits.shape != table.shape:
            raise CheckpointError(f"{where}: table has shape {table.shape}, the config needs "
                                  f"{learner.table.shape}")
        learner.table[:] = table
        learner.visits[:] = visits
        for x, a, r, y, done in contacts:
            learner._contacts.append((int(x), int(a), float(r), int(y), bool(done)))
        return learner
