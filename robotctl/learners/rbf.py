"""Growing Gaussian RBF Q-learning (seed 000, ch. 5: the Khepera version).

Each hidden unit ``i`` holds situation weights ``w_s[i]`` (a state), a Q weight ``w_q[i]`` and
action weights ``w_a[i]`` (the action in [0, 1]; the env's action in [-1, 1] is ``2 a - 1``): a
scalar for the seed's Khepera steering, a vector of ``action_dim`` for its arm's joint
displacements (ch. 4), where ``(b - c_i)^2`` sums over the components and ``1 - a`` is the
opposite displacement. The network starts with no unit. With ``y_i(s, b, c) = exp(-(|s -
w_s[i]|^2 + (b - c_i)^2) / sigma^2)``::

    select(s):     i* = argmax_i y_i with the Q part ((1 - w_q[i]) / 2)^2: "q = 1", the unit
                   most like s among those with the highest Q; if y_i* > accept act w_a[i*],
                   else add the unit {w_s = s, w_q = 0, w_a = U[0, 1]} and act its w_a
    Qmax(s):       w_q[i*] of that same unit (0 with no unit)
    update(s, a, r, q = Qmax(s')) (q = 0 at a terminal transition):
                   i* = argmax_i exp(-(|s - w_s[i]|^2 + (a - w_a[i])^2) / sigma^2)
                   if y_i* > accept:  w_q += eta_q (r + gamma q - w_q);  w_s += eta_s (s - w_s)
                                      r > 0: w_a += eta_a (a - w_a)
                                      r < 0: w_a += eta_a ((1 - a) - w_a)   (pushed to the opposite)
                   else:              add the unit {w_s = s, w_q = r, w_a = a}

A unit with ``w_q = -1`` never accepts under ``select`` (its Q part alone is ``exp(-1 /
sigma^2)``), so a situation known only for its penalties gets a fresh unit and a fresh random
action: that is how the seed's network leaves an action that bumps.

The select rule across the frozen-policy design: a snapshot never changes the network, so its
``greedy`` takes the argmax the seed's select takes, whether or not that unit accepts (issue 20:
a greedy phase must not answer an unfamiliar situation with a random action, which caused about
65 of 215 greedy-test bumps over seeds 0-4): the action of the unit with the highest select
activation, and "straight on" (0, the middle of [0, 1]) with no unit at all. Random actions come
only from the explorer. :meth:`RBFLearner.learn` adds the select unit ``{s, 0, a}`` with the
executed action ``a`` (the explorer's, where the seed draws ``U[0, 1]``) before it applies the
update (which then finds that unit) and reads ``Qmax(s')``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from robotctl.common.atomic_files import save_npz
from robotctl.common.checks import count, finite, require
from robotctl.errors import CheckpointError
from robotctl.learners.base import Experience, Learner, check_dims


@dataclass(frozen=True)
class RBFConfig:
    """Constants of the growing RBF network (defaults: the seed's Khepera chapter; gamma from
    its arm chapter, the Khepera one gives none)."""

    eta_a: float = 0.2
    """Action learning rate, in (0, 1]."""
    eta_s: float = 0.01
    """Situation learning rate, in [0, 1]."""
    eta_q: float = 0.5
    """Q learning rate, in (0, 1]."""
    sigma: float = 0.4
    """Width of the Gaussian units, in state (and [0, 1] action) units, > 0."""
    accept: float = 0.1
    """Activation a unit needs to be updated instead of a new one added, in (0, 1)."""
    gamma: float = 0.5
    """Discount factor, in [0, 1]."""
    max_units: int = 5000
    """Units the network may grow to, in [1, 10^5] (past it the nearest unit is updated
    anyway)."""
    reflexes: bool = False
    """Drive with the seed's two learning reflexes (:mod:`robotctl.loop.reflexes`; steering tasks
    only, training episodes only). Off by default: here they raised the collisions in
    training and in the greedy test (README, "Reward-function design")."""
    no_signal: float = 0.05
    """Reflex 1: "no sensor signal" is every normalised IR reading at most this, in [0, 1)
    (the simulated ring reads 0.02 +- 0.008 with nothing in range)."""
    bump: float = 0.98
    """Reflex 2: "a collision" is a normalised IR reading at least this, in (0, 1]."""

    def __post_init__(self) -> None:
        require("eta_a", self.eta_a, 0 < self.eta_a <= 1, "in (0, 1]")
        require("eta_s", self.eta_s, 0 <= self.eta_s <= 1, "in [0, 1]")
        require("eta_q", self.eta_q, 0 < self.eta_q <= 1, "in (0, 1]")
        require("sigma", self.sigma, finite(self.sigma) and self.sigma > 0, "a number > 0")
        require("accept", self.accept, 0 < self.accept < 1, "in (0, 1)")
        require("gamma", self.gamma, 0 <= self.gamma <= 1, "in [0, 1]")
        require("max_units", self.max_units, count(self.max_units, 1, 10**5),
                "an integer in [1, 100000]")
        require("no_signal", self.no_signal, 0 <= self.no_signal < 1, "in [0, 1)")
        require("bump", self.bump, self.no_signal < self.bump <= 1, "in (no_signal, 1]")


def _to_unit(action: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """Env action in [-1, 1] -> the network's [0, 1], of a unit's action shape."""
    return ((np.clip(np.asarray(action, float), -1.0, 1.0) + 1.0) / 2.0).reshape(shape)


class RBFPolicy:
    """A frozen copy of the network; deterministic (see the module docstring)."""

    def __init__(self, w_s: np.ndarray, w_q: np.ndarray, w_a: np.ndarray, sigma: float,
                 accept: float) -> None:
        self.w_s, self.w_q, self.w_a, self.sigma, self.accept = w_s, w_q, w_a, sigma, accept

    def selected(self, state: np.ndarray) -> tuple[int, float]:
        """``select``'s unit and its activation (the "q = 1" query); (-1, 0) with no unit."""
        if len(self.w_q) == 0:
            return -1, 0.0
        d = np.sum((self.w_s - np.asarray(state, float)) ** 2, axis=1)
        y = np.exp(-(d + ((1.0 - self.w_q) / 2.0) ** 2) / self.sigma ** 2)
        i = int(np.argmax(y))
        return i, float(y[i])

    def familiar(self, state: np.ndarray) -> bool:
        """Some unit accepts ``state`` under ``select`` (activation above ``accept``)."""
        return self.selected(state)[1] > self.accept

    def q_max(self, state: np.ndarray) -> float:
        """``Qmax(s)``: the selected unit's Q weight, 0 with no unit."""
        i, _ = self.selected(state)
        return float(self.w_q[i]) if i >= 0 else 0.0

    def greedy(self, state: np.ndarray) -> np.ndarray:
        """The selected unit's action in [-1, 1], shape (action_dim,), whether or not it
        accepts ``state``; 0 ("straight on") with no unit. Never random."""
        i, _ = self.selected(state)
        if i < 0:
            return np.zeros(max(1, int(np.prod(self.w_a.shape[1:]))))
        return np.atleast_1d(2.0 * self.w_a[i] - 1.0)

    def matched(self, state: np.ndarray, action01: np.ndarray) -> tuple[int, float]:
        """``update``'s unit for (state, action in [0, 1] of a unit's action shape) and its
        activation."""
        if len(self.w_q) == 0:
            return -1, 0.0
        d = np.sum((self.w_s - np.asarray(state, float)) ** 2, axis=1)
        da = (action01 - self.w_a) ** 2
        y = np.exp(-(d + da.reshape(len(da), -1).sum(axis=1)) / self.sigma ** 2)
        i = int(np.argmax(y))
        return i, float(y[i])

    def q_values(self, state: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Q of the unit matching (state, a) for each row of ``actions`` (M, action_dim); 0
        with none."""
        return np.array([self._q(state, a) for a in np.asarray(actions, float)])

    def values(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Q of the unit matching each pair of rows; (M,)."""
        return np.array([self._q(s, a) for s, a in zip(np.asarray(states, float),
                                                       np.asarray(actions, float),
                                                       strict=True)])

    def _q(self, state: np.ndarray, action: np.ndarray) -> float:
        i, _ = self.matched(state, _to_unit(action, self.w_a.shape[1:]))
        return float(self.w_q[i]) if i >= 0 else 0.0


class RBFLearner(Learner):
    """The growing RBF Q-learner; see the module docstring.

    Args:
        state_dim: length of a state vector.
        action_dim: length of the action: 1 (the seed's steering, ``w_a`` of shape (n,)) or
            more (its arm's joint displacements, ``w_a`` of shape (n, action_dim)).
        config: constants; ``None`` uses the seed's.
        seed: kept for the learner interface and checkpoints; the network draws nothing.
    """

    kind = "rbf"

    def __init__(self, state_dim: int, action_dim: int, config: RBFConfig | None = None,
                 seed: int = 0) -> None:
        check_dims("rbf", state_dim, action_dim)
        self.config = config if config is not None else RBFConfig()
        self.state_dim, self.action_dim, self.seed = state_dim, action_dim, seed
        self._action_shape = () if action_dim == 1 else (action_dim,)
        self.w_s = np.zeros((0, state_dim))
        self.w_q = np.zeros(0)
        self.w_a = np.zeros((0, *self._action_shape))

    @property
    def units(self) -> int:
        return len(self.w_q)

    def _policy(self) -> RBFPolicy:
        return RBFPolicy(self.w_s, self.w_q, self.w_a, self.config.sigma, self.config.accept)

    def _add(self, s: np.ndarray, q: float, a: np.ndarray) -> None:
        self.w_s = np.vstack([self.w_s, s])
        self.w_q = np.append(self.w_q, q)
        self.w_a = np.concatenate([self.w_a, [a]])

    def learn(self, experience: Experience) -> None:
        """The update rule on one transition (see the module docstring)."""
        cfg = self.config
        s = np.asarray(experience.state, float)
        a = _to_unit(experience.action, self._action_shape)
        r = float(experience.reward)
        room = self.units < cfg.max_units
        if room and not self._policy().familiar(s):
            self._add(s, 0.0, a)  # select's unit, acted on
            room = self.units < cfg.max_units
        policy = self._policy()
        q = 0.0 if experience.done else policy.q_max(experience.next_state)
        i, y = policy.matched(s, a)
        if y <= cfg.accept and room:
            self._add(s, r, a)
            return
        self.w_q[i] += cfg.eta_q * (r + cfg.gamma * q - self.w_q[i])
        self.w_s[i] += cfg.eta_s * (s - self.w_s[i])
        if r > 0:
            self.w_a[i] += cfg.eta_a * (a - self.w_a[i])
        elif r < 0:
            self.w_a[i] += cfg.eta_a * ((1.0 - a) - self.w_a[i])

    def snapshot(self) -> RBFPolicy:
        """An independent frozen copy of the units."""
        return RBFPolicy(self.w_s.copy(), self.w_q.copy(), self.w_a.copy(), self.config.sigma,
                         self.config.accept)

    def save(self, path: Path, *, extra: dict | None = None) -> None:
        """Checkpoint the units."""
        meta = {"config": asdict(self.config), "state_dim": self.state_dim,
                "action_dim": self.action_dim, "seed": self.seed}
        save_npz(path, self.kind, {"w_s": self.w_s, "w_q": self.w_q, "w_a": self.w_a}, meta,
                 extra)

    @classmethod
    def restore(cls, arrays: dict[str, np.ndarray], meta: dict, where: str) -> RBFLearner:
        """Rebuild a learner from :meth:`save` output; ``where`` names the file in errors."""
        try:
            learner = cls(meta["state_dim"], meta["action_dim"], RBFConfig(**meta["config"]),
                          meta["seed"])
            w_s, w_q, w_a = arrays["w_s"], arrays["w_q"], arrays["w_a"]
        except (KeyError, TypeError, ValueError) as e:
            raise CheckpointError(f"{where}: bad rbf checkpoint ({e!r})") from e
        n = len(w_q)
        if w_s.shape != (n, learner.state_dim) or w_a.shape != (n, *learner._action_shape):
            raise CheckpointError(f"{where}: unit arrays of shapes {w_s.shape}, {w_q.shape}, "
                                  f"{w_a.shape} do not match a {learner.state_dim}-d state and "
                                  f"{learner.action_dim}-d action")
        learner.w_s, learner.w_q, learner.w_a = w_s.astype(float), w_q.astype(float), \
            w_a.astype(float)
        return learner
