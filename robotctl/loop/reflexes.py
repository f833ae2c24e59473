"""The growing RBF learner's two learning reflexes (seed 000, ch. 5), for the steering tasks.

1. **No signal**: when every IR reading is at most ``no_signal`` (nothing within range), the
   robot takes the task's reflex action instead of the explorer's: straight on for obstacle
   avoidance, 20 deg clockwise then forward for wall following (the task's
   ``reflex_turn_rad``).
2. **Collision**: when a reading after a move is at least ``bump`` (contact: the sensor
   saturates within ~5 mm), the move's forward step is undone, driven back, before the next
   action. The move's experience is learned as it was sensed (with its penalty); the next
   action is chosen from the reading after the undo.

They act in training episodes only: :class:`~robotctl.loop.controller.Controller` never consults
them in greedy evaluation ("removed during testing"). What they make the robot do is learned like
any other experience, so the network also has units for "nothing in sight".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Reflexes:
    """The two reflexes over a normalised IR state (readings in [0, 1]).

    Attributes:
        no_signal: "no sensor signal" is every reading at most this, in [0, 1).
        bump: "a collision" is any reading at least this, in (0, 1].
        action: reflex 1's action, shape (1,), in [-1, 1].
    """

    no_signal: float
    bump: float
    action: np.ndarray

    def no_signal_action(self, state: np.ndarray) -> np.ndarray | None:
        """Reflex 1's action when ``state`` has no signal, else None."""
        return self.action.copy() if float(np.max(state)) <= self.no_signal else None

    def bumped(self, state: np.ndarray) -> bool:
        """Reflex 2's trigger: some reading of ``state`` is at contact."""
        return float(np.max(state)) >= self.bump
