"""The corridor's four discrete actions and their encoding as one continuous action in [-1, 1].

A discrete learner (the masked Q-table), the supervisor and the explorers speak in codes; the
env and the continuous learners in action vectors. Code ``k`` of ``n`` is the centre of the
``k``-th of ``n`` equal intervals of [-1, 1].

>>> action_code(action_vector(2))
2
"""

from __future__ import annotations

import math

import numpy as np

ACTIONS = ("stop", "forward", "right", "left")
"""Discrete actions by code."""


def action_vector(code: int) -> np.ndarray:
    """The action vector of discrete action ``code`` (0 Stop, 1 Forward, 2 Right, 3 Left)."""
    return np.array([-1.0 + (2 * int(code) + 1) / len(ACTIONS)])


def action_code(action: np.ndarray) -> int:
    """The discrete action an action vector in [-1, 1] stands for."""
    a = float(np.asarray(action, dtype=float).reshape(-1)[0])
    return int(np.clip(math.floor((a + 1.0) / 2.0 * len(ACTIONS)), 0, len(ACTIONS) - 1))
