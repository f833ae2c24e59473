"""Hand-written reactive rules on the Khepera ring's eight readings and the steering tasks'
action (a turn in [-1, 1], positive to the left, then a forward move): the experiments'
``hand_rule`` arms and ``bench.khepera_rules``.

``s``: the readings normalised to [0, 1], index 0 the left sensor, 5 the right one, 6-7 the rear.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from robotctl.learners.compact import DIRECTIONS, freest_direction, front_directions

Rule = Callable[[np.ndarray], float]


def freest(s: np.ndarray) -> float:
    """Obstacle avoidance: straight on while the front pair and the diagonals read below 0.1,
    else steer the least-read of the five front directions (each reading spread to 0.7 of its
    neighbours'). 0 contacts in 1000 greedy moves in ``constrained`` for 9 of seeds 0-9."""
    ahead = front_directions(s)
    if ahead[2] < 0.1 and max(s[1], s[4]) < 0.1:
        return 0.0
    return float(DIRECTIONS[freest_direction(s)])


def away(turn: float) -> Rule:
    """Obstacle avoidance: turn ``turn`` (1 = the task's largest turn) away from the busier
    side when the front pair reads above 0.15; a diagonal above 0.3 turns half as far, a side
    above 0.5 a fifth; otherwise straight on."""
    def rule(s: np.ndarray) -> float:
        side = 1.0 if s[3] + s[4] + s[5] >= s[0] + s[1] + s[2] else -1.0
        if max(s[2], s[3]) > 0.15:
            return turn * side
        if max(s[1], s[4]) > 0.3:
            return 0.5 * side
        return 0.2 * side if max(s[0], s[5]) > 0.5 else 0.0
    return rule


def right_wall_follower(s: np.ndarray) -> float:
    """Right-wall following: turn left fully when the front reads above 0.3, right fully when
    the right pair reads nothing (below 0.08), else steer the right sensor to 0.4."""
    front = max(s[2], s[3], 0.8 * s[1], 0.8 * s[4])
    if front > 0.3:
        return 1.0
    if s[5] < 0.08 and s[4] < 0.08:
        return -1.0
    return float(np.clip(3.0 * (s[5] - 0.4) + 2.0 * s[4], -1, 1))


OBSTACLE_RULES: dict[str, Rule] = {"away-90": away(1.0), "away-67": away(0.75), "freest": freest}
"""The obstacle-avoidance rules by name (``bench.khepera_rules``)."""
