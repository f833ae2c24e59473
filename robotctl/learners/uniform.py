"""The baseline learner (``--learner random``): learns nothing, acts uniformly at random."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from robotctl.common.atomic_files import save_npz
from robotctl.errors import CheckpointError
from robotctl.learners.base import Experience, Learner, check_dims


class UniformPolicy:
    """Uniform random actions in [-1, 1]^action_dim from its own seeded generator."""

    def __init__(self, action_dim: int, rng: np.random.Generator) -> None:
        self._action_dim, self._rng = action_dim, rng

    def greedy(self, state: np.ndarray) -> np.ndarray:
        """A fresh uniform random action (``state`` is ignored), shape (action_dim,)."""
        return self._rng.uniform(-1.0, 1.0, self._action_dim)

    def q_values(self, state: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Zeros: this policy values every action alike; returns (M,)."""
        return np.zeros(len(actions))

    def values(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Zeros, one per pair of rows; returns (M,)."""
        return np.zeros(len(actions))


class UniformLearner(Learner):
    """Learns nothing. :meth:`snapshot` returns the same policy every time: there is no model
    to freeze, and one generator keeps the action sequence independent of how often the
    controller takes snapshots (only the control thread draws from it).

    Args:
        state_dim: length of a state vector (unused, kept for the common signature).
        action_dim: length of an action vector.
        seed: seeds the policy's generator.
    """

    kind = "random"

    def __init__(self, state_dim: int, action_dim: int, seed: int = 0) -> None:
        check_dims("random", state_dim, action_dim)
        self.state_dim, self.action_dim, self.seed = state_dim, action_dim, seed
        self.rng = np.random.default_rng(seed)
        self._policy = UniformPolicy(action_dim, self.rng)

    def learn(self, experience: Experience) -> None:
        """Ignore the experience."""

    def snapshot(self) -> UniformPolicy:
        """The (shared, stateless apart from its generator) random policy."""
        return self._policy

    def save(self, path: Path, *, extra: dict | None = None) -> None:
        """Checkpoint the generator state, so a loaded baseline continues the same sequence."""
        meta = {
            "state_dim": self.state_dim,
            "action_dim": self.action_dim,
            "seed": self.seed,
            "rng": self.rng.bit_generator.state,
        }
        save_npz(path, self.kind, {}, meta, extra)

    @classmethod
    def restore(cls, arrays: dict[str, np.ndarray], meta: dict, where: str) -> UniformLearner:
        """Rebuild a learner from :meth:`save` output; ``where`` names the file in errors."""
        try:
            learner = cls(meta["state_dim"], meta["action_dim"], meta["seed"])
            learner.rng.bit_generator.state = meta["rng"]
        except (KeyError, TypeError, ValueError) as e:
            raise CheckpointError(f"{where}: bad random checkpoint ({e!r})") from e
        return learner
