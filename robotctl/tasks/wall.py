"""Khepera right-wall following (seed 000, sec. 5): keep the wall on the right at a steady
distance.

A :class:`~robotctl.tasks.steering.SteeringTask` whose RF watches the right sensor ``s6``
(index 5). The default, :data:`WALL_CONTACT_RF`, penalises losing the wall, pressing against it
and contact itself (``contact``: see :mod:`robotctl.tasks.steering`), the penalty first::

    -1 if s6 < theta_minus or s6 > 0.65 or contact;  else +1 if |s6(t) - s6(t-1)| < theta_plus;
    0 otherwise

0.65 is a fixed number, not a parameter (UPA tunes one per list): the simulated ring reads
0.60-0.62 15 mm from a wall and 0.65-0.75 pressed against it, where the seed's RF paid most
reliably (a saturated sensor is quieter).

Seed 000's own RF (the preset ``seed000``), :data:`WALL_RF`::

    +1 if |s6(t) - s6(t-1)| < theta_plus;  -1 if s6 < theta_minus;  0 otherwise

with the *penalty* taking priority when both hold (the seed does not say which wins here): with
reward priority, a robot far from every wall, whose right sensor reads a steady nothing, would
be rewarded for it.

The parameters start where the seed's runs did, for plain Q-learning and Dynamic-UPA alike:
theta+ 0.3 and theta- just above a null reading (the seed's 0.001: "theta- could not be zero or
the robot will never receive a negative reinforcement"; 0.05 here, where the simulated ring
reads 0.02 +- 0.008 with nothing in range).

The learning reflex for "nothing in sight" turns 20 deg clockwise before the forward move (the
seed's; obstacle avoidance goes straight on).

Episodes start on one of the arena's start marks (the simulated course's are 15 mm from a wall,
facing along it with the wall on the right), chosen at random.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from robotctl.reward.expression import EstimatorSpec, RewardConfig
from robotctl.tasks.base import Start
from robotctl.tasks.steering import SteeringTask, check_motion

WALL_RF = RewardConfig(
    positive="dright < theta_plus", negative="right < theta_minus", priority="negative",
    estimators={"right": EstimatorSpec("ir", index=(5,)),
                "dright": EstimatorSpec("ir", index=(5,), difference=True, absolute=True)},
    parameters={"theta_plus": 0.3, "theta_minus": 0.05},
)
WALL_CONTACT_RF = RewardConfig(
    positive="dright < theta_plus",
    negative="right < theta_minus or right > 0.65 or contact > 0.5", priority="negative",
    estimators={**WALL_RF.estimators, "contact": EstimatorSpec("contact", kind="maximum")},
    parameters={"theta_plus": 0.3, "theta_minus": 0.05},
)
START_MARKS = 4


@dataclass(frozen=True)
class WallConfig:
    """The wall-following task (TOML table ``[wall]``, its RF ``[wall.reward]``); the fields
    are :class:`~robotctl.tasks.obstacle.ObstacleConfig`'s (``reward`` default
    :data:`WALL_CONTACT_RF`, the seed's :data:`WALL_RF`)."""

    steps_per_episode: int = 200
    max_turn_rad: float = math.pi / 4
    forward_m: float = 0.015
    speed: float = 0.5
    wheel_base_m: float = 0.053
    max_speed_mps: float = 0.08
    reward: RewardConfig = field(default_factory=lambda: WALL_CONTACT_RF)

    def __post_init__(self) -> None:
        check_motion(self)


class WallTask(SteeringTask):
    """Right-wall following; see the module docstring."""

    name = "wall"
    reflex_turn_rad = -math.radians(20)

    def start(self, rng: np.random.Generator) -> Start:
        k = int(rng.integers(START_MARKS))
        return Start(label=f"start mark {k}", heading_rad=0.0, marked=k)
