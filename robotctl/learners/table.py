"""Standard Q-learning (seed eq. 7) on a rasterised state space and a rasterised action set.

States are binned per dimension over [state_low, state_high] (values outside fall in the edge
cells; the upper bound itself falls in the last cell); actions over [-1, 1] per component, each
cell standing for its centre. The update for a transition (x, a, r, y)::

    Q(x, a) <- (1 - alpha) Q(x, a) + alpha (r + gamma max_b Q(y, b))     (no max term when done)

with x, a, y the cells of the state, action and next state.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from robotctl.common.atomic_files import save_npz
from robotctl.common.checks import (
    count,
    require,
)
from robotctl.errors import CheckpointError, ConfigError
from robotctl.learners.base import Experience, Learner, check_dims

MAX_BINS = 10**4  # cells per dimension
MAX_TABLE = 10**7  # entries of the whole table: 80 MB of float64 (twice: values, priorities)


@dataclass(frozen=True)
class RasterConfig:
    """Hyper-parameters of the rasterised Q-table (defaults tuned on the centre-task twin)."""

    state_bins: tuple[int, ...] = (10,)
    """Cells per state dimension (or one value for all), each in [1, 10^4]; the whole table
    (state cells times action cells) holds at most 10^7 entries (80 MB)."""
    state_low: tuple[float, ...] = (0.0,)
    """Lower state bound per dimension (or one value for all)."""
    state_high: tuple[float, ...] = (1.0,)
    """Upper state bound per dimension (or one value for all)."""
    action_bins: tuple[int, ...] = (5,)
    """Cells per action dimension over [-1, 1] (or one value for all), each in [1, 10^4]."""
    alpha: float = 0.3
    """Learning rate of eq. 7, in (0, 1]."""
    gamma: float = 0.7
    """Discount factor, in [0, 1]."""
    q_init: float = 0.0
    """Initial value of every table entry, in reward units."""

    def __post_init__(self) -> None:
        checks = [
            ("state_bins", len(self.state_bins) > 0
             and all(count(b, 1, MAX_BINS) for b in self.state_bins),
             f"counts in [1, {MAX_BINS}]"),
            ("action_bins", len(self.action_bins) > 0
             and all(count(b, 1, MAX_BINS) for b in self.action_bins),
             f"counts in [1, {MAX_BINS}]"),
            ("alpha", 0 < self.alpha <= 1, "in (0, 1]"),
            ("gamma", 0 <= self.gamma <= 1, "in [0, 1]"),
        ]
        for name, ok, expected in checks:
            require(name, getattr(self, name), ok, expected)


def _per_dim(name: str, values: tuple, dim: int) -> np.ndarray:
    if len(values) not in (1, dim):
        raise ConfigError(f"raster.{name}: expected 1 or {dim} values, got {len(values)}")
    return np.broadcast_to(np.asarray(values), (dim,)).copy()


class Raster:
    """Equal cells over a box: ``bins[j]`` cells over ``[low[j], high[j]]`` per dimension."""

    def __init__(self, bins: np.ndarray, low: np.ndarray, high: np.ndarray) -> None:
        if np.any(high <= low):
            raise ConfigError(f"raster: high must exceed low, got {low} and {high}")
        self.bins, self.low, self.high = bins.astype(np.intp), low.astype(float), high.astype(float)
        self._strides = np.cumprod(np.r_[self.bins[1:], 1][::-1])[::-1].astype(np.intp)
        self.size = int(np.prod(self.bins))

    def index(self, points: np.ndarray) -> np.ndarray:
        """Flat cell index (row-major) of each point; ``points`` (..., d) -> (...). Clipped."""
        frac = (np.asarray(points, dtype=float) - self.low) / (self.high - self.low)
        cells = np.clip(np.floor(frac * self.bins).astype(np.intp), 0, self.bins - 1)
        return cells @ self._strides

    def centres(self) -> np.ndarray:
        """Centre of every cell in flat-index order, (size, d)."""
        axes = [
            self.low[j] + (np.arange(n) + 0.5) * (self.high[j] - self.low[j]) / n
            for j, n in enumerate(self.bins)
        ]
        return np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)


class RasterPolicy:
    """A frozen copy of a Q-table. Ties between equal entries go to a fixed seeded priority."""

    def __init__(
        self, table: np.ndarray, priority: np.ndarray, states: Raster, actions: Raster
    ) -> None:
        self._table, self._priority = table, priority
        self._states, self._actions = states, actions
        self._centres = actions.centres()

    def greedy(self, state: np.ndarray) -> np.ndarray:
        """Centre of the best action cell in ``state``'s cell, shape (action_dim,)."""
        s = self._states.index(state)
        row = self._table[s]
        best = np.argmax(np.where(row == row.max(), self._priority[s], -1.0))
        return self._centres[best].copy()

    def q_values(self, state: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """The table entry of the action cell each row of ``actions`` (M, d) falls in; (M,)."""
        return self._table[self._states.index(state), self._actions.index(actions)]

    def values(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """The entry of each pair ``(states[i], actions[i])``, rows (M, d) each; (M,)."""
        return self._table[self._states.index(states), self._actions.index(actions)]


class RasterLearner(Learner):
    """Tabular Q-learning on rasterised states and actions.

    Args:
        state_dim: length of a state vector.
        action_dim: length of an action vector (each component in [-1, 1]).
        config: hyper-parameters; ``None`` uses the tuned defaults.
        seed: seeds the tie-breaking priorities.
    """

    kind = "raster"

    def __init__(
        self, state_dim: int, action_dim: int, config: RasterConfig | None = None, seed: int = 0
    ) -> None:
        check_dims("raster", state_dim, action_dim)
        self.config = cfg = config if config is not None else RasterConfig()
        self.state_dim, self.action_dim, self.seed = state_dim, action_dim, seed
        cells = (math.prod(int(b) for b in _per_dim("state_bins", cfg.state_bins, state_dim))
                 * math.prod(int(b) for b in _per_dim("action_bins", cfg.action_bins,
                                                        action_dim)))
        if cells > MAX_TABLE:
            raise ConfigError(f"raster.state_bins: expected a table of at most {MAX_TABLE} "
                              f"entries (state cells times action cells), got {cells}")
        self.states = Raster(
            _per_dim("state_bins", cfg.state_bins, state_dim),
            _per_dim("state_low", cfg.state_low, state_dim),
            _per_dim("state_high", cfg.state_high, state_dim),
        )
        self.actions = Raster(
            _per_dim("action_bins", cfg.action_bins, action_dim),
            -np.ones(action_dim),
            np.ones(action_dim),
        )
        self.table = np.full((self.states.size, self.actions.size), float(cfg.q_init))
        self.priority = np.random.default_rng(seed).random(self.table.shape)

    def learn(self, experience: Experience) -> None:
        """Apply eq. 7 to the cells of the transition."""
        cfg = self.config
        s = self.states.index(experience.state)
        a = self.actions.index(experience.action)
        target = float(experience.reward)
        if not experience.done:
            target += cfg.gamma * self.table[self.states.index(experience.next_state)].max()
        self.table[s, a] += cfg.alpha * (target - self.table[s, a])

    def snapshot(self) -> RasterPolicy:
        """An independent frozen copy of the table (the priorities never change: shared)."""
        return RasterPolicy(self.table.copy(), self.priority, self.states, self.actions)

    def save(self, path: Path, *, extra: dict | None = None) -> None:
        """Checkpoint the table and its tie-breaking priorities."""
        meta = {
            "config": asdict(self.config),
            "state_dim": self.state_dim,
            "action_dim": self.action_dim,
            "seed": self.seed,
        }
        save_npz(path, self.kind, {"table": self.table, "priority": self.priority}, meta, extra)

    @classmethod
    def restore(cls, arrays: dict[str, np.ndarray], meta: dict, where: str) -> RasterLearner:
        """Rebuild a learner from :meth:`save` output; ``where`` names the file in errors."""
        try:
            config = RasterConfig(
                **{k: tuple(v) if isinstance(v, list) else v for k, v in meta["config"].items()}
            )
            learner = cls(meta["state_dim"], meta["action_dim"], config, meta["seed"])
            table, priority = arrays["table"], arrays["priority"]
        except (KeyError, TypeError, ValueError) as e:
            raise CheckpointError(f"{where}: bad raster checkpoint ({e!r})") from e
        if table.shape != learner.table.shape or priority.shape != table.shape:
            raise CheckpointError(
                f"{where}: table has shape {table.shape}, the config needs {learner.table.shape}"
            )
        learner.table[:] = table
        learner.priority[:] = priority
        return learner
