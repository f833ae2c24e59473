"""A minimal two-joint planar arm with joint limits (seed 000, sec. 4.3: two consecutive links of a
Scorbot ER VII, rotational joints in one plane, linear joint encoders).

Joint angles ``q`` (rad) are limited to ``[lower, upper]`` per joint (defaults: the seed's imposed
limits IB1 = 0.05, SB1 = 1.85, IB2 = -2.4, SB2 = 1.33; IB2 is the OCR's "[82:24" read as -2.4).
A move adds a displacement and stops each joint at its limit, counting an *overbound* when one is
reached. :meth:`PlanarArm.bound_distances` is what the arm's RF estimators read: the distances
``(q1 - IB1, SB1 - q1, q2 - IB2, SB2 - q2)``, rad. The *hot region* of width ``a`` is where the
nearest limit is at most ``a`` away.
"""

from __future__ import annotations

import numpy as np


class PlanarArm:
    """Two rotational joints with limits.

    Args:
        lower, upper: joint limits, rad, ``lower < upper`` per joint.
    """

    def __init__(self, lower: tuple[float, float] = (0.05, -2.4),
                 upper: tuple[float, float] = (1.85, 1.33)) -> None:
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        if self.lower.shape != (2,) or self.upper.shape != (2,) or np.any(
                self.upper <= self.lower):
            raise ValueError(f"joint limits must be two pairs lower < upper, got {lower}, {upper}")
        self.q = (self.lower + self.upper) / 2
        self.overbounds = 0

    def place(self, q: np.ndarray) -> None:
        """Put the joints at ``q`` (rad), which must lie within the limits."""
        q = np.asarray(q, float)
        if np.any(q < self.lower) or np.any(q > self.upper):
            raise ValueError(f"joint angles {q} outside the limits {self.lower}..{self.upper}")
        self.q = q.copy()

    def move(self, dq: np.ndarray) -> bool:
        """Add ``dq`` (rad) to the joints, stopping at the limits; True if a limit was hit."""
        target = self.q + np.asarray(dq, float)
        self.q = np.clip(target, self.lower, self.upper)
        hit = bool(np.any(self.q != target))
        self.overbounds += hit
        return hit

    def bound_distances(self) -> np.ndarray:
        """``(q1 - IB1, SB1 - q1, q2 - IB2, SB2 - q2)``, rad, each >= 0."""
        return np.array([self.q[0] - self.lower[0], self.upper[0] - self.q[0],
                         self.q[1] - self.lower[1], self.upper[1] - self.q[1]])

    def in_hot_region(self, a: float) -> bool:
        """The nearest limit is at most ``a`` rad away."""
        return bool(self.bound_distances().min() <= a)

    def random_configuration(self, rng: np.random.Generator) -> np.ndarray:
        """Joint angles uniform over the limits (random exploration's situations)."""
        return rng.uniform(self.lower, self.upper)
