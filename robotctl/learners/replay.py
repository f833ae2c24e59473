"""Persistent excitation: a ring buffer of past transitions to re-present to a learner.

Gaskett et al. keep a learner from forgetting what it saw earlier by re-presenting past samples
after each new one; the seed tried random past samples and the most recent ones. The buffer stores
transitions as rows of preallocated arrays, so picking and gathering a replay batch is a few numpy
calls.
"""

from __future__ import annotations

import numpy as np

from robotctl.errors import CheckpointError, ConfigError

REPLAY_MODES = ("random", "recent")

_FIELDS = ("states", "actions", "rewards", "next_states", "dones")


class ReplayBuffer:
    """The last ``capacity`` transitions, oldest overwritten first.

    Args:
        capacity: rows kept (>= 1).
        state_dim: length of a state vector.
        action_dim: length of an action vector.
    """

    def __init__(self, capacity: int, state_dim: int, action_dim: int) -> None:
        if capacity < 1:
            raise ConfigError(f"replay capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self.states = np.zeros((capacity, state_dim))
        self.actions = np.zeros((capacity, action_dim))
        self.rewards = np.zeros(capacity)
        self.next_states = np.zeros((capacity, state_dim))
        self.dones = np.zeros(capacity, dtype=bool)
        self.size = 0
        self.head = 0  # row the next transition goes to

    def __len__(self) -> int:
        return self.size

    def add(
        self,
        state: np.ndarray,
        action: np.ndarray,
        reward: float,
        next_state: np.ndarray,
        done: bool,
    ) -> None:
        """Store one transition, overwriting the oldest when full."""
        i = self.head
        self.states[i] = state
        self.actions[i] = action
        self.rewards[i] = reward
        self.next_states[i] = next_state
        self.dones[i] = done
        self.head = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def pick(self, k: int, mode: str, rng: np.random.Generator) -> np.ndarray:
        """Row indices of up to ``k`` stored transitions.

        ``"random"``: ``min(k, len)`` rows drawn uniformly with replacement;
        ``"recent"``: the ``min(k, len)`` most recently added rows, newest first.
        """
        count = min(k, self.size)
        if count == 0:
            return np.zeros(0, dtype=np.intp)
        if mode == "random":
            return rng.integers(0, self.size, count)
        if mode == "recent":
            return (self.head - 1 - np.arange(count)) % self.capacity
        raise ConfigError(f"replay mode must be one of {REPLAY_MODES}, got {mode!r}")

    def arrays(self) -> dict[str, np.ndarray]:
        """The stored rows, oldest first, for a checkpoint."""
        order = (self.head - self.size + np.arange(self.size)) % self.capacity
        return {f"replay_{name}": getattr(self, name)[order] for name in _FIELDS}

    def restore(self, arrays: dict[str, np.ndarray], where: str) -> None:
        """Refill from :meth:`arrays` output; ``where`` names the checkpoint in errors."""
        try:
            rows = {name: arrays[f"replay_{name}"] for name in _FIELDS}
        except KeyError as e:
            raise CheckpointError(f"{where}: missing array {e.args[0]!r}") from None
        n = len(rows["rewards"])
        if n > self.capacity or any(len(a) != n for a in rows.values()):
            raise CheckpointError(f"{where}: replay arrays do not fit a buffer of {self.capacity}")
        try:
            for name, a in rows.items():
                getattr(self, name)[:n] = a
        except ValueError as e:
            raise CheckpointError(f"{where}: replay arrays have the wrong shape ({e})") from e
        self.size = n
        self.head = n % self.capacity
