"""What every learner provides, and the experience record they learn from.

A learner owns a model that it trains with :meth:`Learner.learn`; the control thread never
touches it. :meth:`Learner.snapshot` returns a frozen :class:`Policy`, an independent copy that is
safe to read from another thread while the learner keeps training.

States and actions are float vectors: states as the task defines them (the centre task: patch
position normalised to [0, 1]), actions normalised to [-1, 1] per component.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from robotctl.errors import ConfigError


@dataclass(frozen=True)
class Experience:
    """One transition: in ``state`` the robot did ``action``, got ``reward`` and saw ``next_state``.

    ``done`` marks a terminal transition (no bootstrapping from ``next_state``).
    """

    state: np.ndarray
    action: np.ndarray
    reward: float
    next_state: np.ndarray
    done: bool = False


class Policy(Protocol):
    """A frozen model: what the control thread asks of a snapshot."""

    def greedy(self, state: np.ndarray) -> np.ndarray:
        """The action with the highest value in ``state``, shape ``(action_dim,)``, in [-1, 1]."""
        ...

    def q_values(self, state: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Q(state, a) for each row of ``actions`` ``(M, action_dim)``; returns ``(M,)``."""
        ...

    def values(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Q(states[i], actions[i]) for paired rows ``(M, state_dim)`` and ``(M, action_dim)``;
        returns ``(M,)`` (the offline parameter test predicts a whole test set at once)."""
        ...


class WirePolicy(Policy, Protocol):
    """A policy that also exposes its wires (for the adaptive wire-spread exploration)."""

    def wires(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Wire actions ``(n, action_dim)`` and values ``(n,)`` in ``state``."""
        ...


def check_dims(kind: str, state_dim: int, action_dim: int) -> None:
    """Raise ConfigError unless both dimensions are at least 1; ``kind`` names the learner."""
    if state_dim < 1 or action_dim < 1:
        raise ConfigError(
            f"{kind}: state_dim and action_dim must be >= 1, got {state_dim} and {action_dim}"
        )


class Learner(ABC):
    """A trainable model. Subclasses name themselves in ``kind`` (used in checkpoints)."""

    kind: str

    @abstractmethod
    def learn(self, experience: Experience) -> None:
        """Update the model from one experience (and any replay the learner does)."""

    @abstractmethod
    def snapshot(self) -> Policy:
        """An independent frozen copy of the current model."""

    @abstractmethod
    def save(self, path: Path, *, extra: dict | None = None) -> None:
        """Write a checkpoint atomically (write a temporary file, then rename); ``extra`` is kept
        beside the model for the caller (:func:`robotctl.common.atomic_files.read_extra`)."""
