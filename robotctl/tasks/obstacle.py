"""Khepera obstacle avoidance (seed 000, sec. 5): steer away from obstacles, never bump.

A :class:`~robotctl.tasks.steering.SteeringTask`. The default RF, :data:`CONTACT_RF`, never
rewards a move that touched something and penalises contact itself (``contact``: see
:mod:`robotctl.tasks.steering`), with ``near = max_i s_i`` the nearest object::

    -1 if contact or near > theta_minus;  else +1 if d(near) < theta_plus;  0 otherwise

Seed 000's own RFs (the preset ``seed000``) are :data:`INTEGRAL_RF`, over the integral estimator
``rho = sum_{1..6} s_i + 2 sum_{7..8} s_i`` (rear sensors weigh double)::

    +1 if d(rho) < theta_plus;  -1 if rho > theta_minus;  0 otherwise   (reward has priority)

and :data:`MAXIMUM_RF`, the same with ``near``, which the seed found avoids small obstacles the
integral one hits. With reward priority they pay for bumps: pressed against a pin ``near`` stays
at 1.0, ``d(near)`` is 0 < theta+ and +1 wins the tie (about a third of the collision moves under
random actions in ``obstacle``). Episodes start anywhere free in the arena, facing a random
heading. Parameters: the seed's UPA results for its robot (integral 0.2 / 1.8, maximum 0.04 /
0.94); tune them for another arena with ``robotctl tune-rf``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from robotctl.reward.expression import EstimatorSpec, RewardConfig
from robotctl.tasks.base import Start
from robotctl.tasks.steering import SteeringTask, check_motion

_RHO = EstimatorSpec("ir", weights=(1, 1, 1, 1, 1, 1, 2, 2))
_MAX = EstimatorSpec("ir", kind="maximum")

INTEGRAL_RF = RewardConfig(
    positive="drho < theta_plus", negative="rho > theta_minus",
    estimators={"rho": _RHO, "drho": EstimatorSpec("ir", weights=_RHO.weights, difference=True)},
    parameters={"theta_plus": 0.2, "theta_minus": 1.8},
)
MAXIMUM_RF = RewardConfig(
    positive="dnear < theta_plus", negative="near > theta_minus",
    estimators={"near": _MAX, "dnear": EstimatorSpec("ir", kind="maximum", difference=True)},
    parameters={"theta_plus": 0.04, "theta_minus": 0.94},
)

CONTACT_RF = RewardConfig(
    positive="dnear < theta_plus", negative="contact > 0.5 or near > theta_minus",
    priority="negative",
    estimators={"near": _MAX, "dnear": EstimatorSpec("ir", kind="maximum", difference=True),
                "contact": EstimatorSpec("contact", kind="maximum")},
    parameters={"theta_plus": 0.04, "theta_minus": 0.94},
)


@dataclass(frozen=True)
class ObstacleConfig:
    """The obstacle-avoidance task (TOML table ``[obstacle]``, its RF ``[obstacle.reward]``).

    Attributes:
        steps_per_episode: moves per episode, >= 1.
        max_turn_rad: deviation for an action of +-1, rad, in (0, pi].
        forward_m: the forward move after each turn, m.
        speed: normalised wheel speed of the turn and the move, in (0, 1].
        wheel_base_m, max_speed_mps: the robot's (Khepera II: 53 mm; 0.08 m/s at speed 1 with
            the serial driver's ``max_speed=10``), to time the move.
        reward: the RF (default :data:`CONTACT_RF`; the seed's: :data:`INTEGRAL_RF`,
            :data:`MAXIMUM_RF`).
    """

    steps_per_episode: int = 200
    max_turn_rad: float = math.pi / 2
    forward_m: float = 0.02
    speed: float = 0.5
    wheel_base_m: float = 0.053
    max_speed_mps: float = 0.08
    reward: RewardConfig = field(default_factory=lambda: CONTACT_RF)

    def __post_init__(self) -> None:
        check_motion(self)


class ObstacleTask(SteeringTask):
    """Obstacle avoidance; see the module docstring."""

    name = "obstacle"

    def start(self, rng: np.random.Generator) -> Start:
        u, v = rng.uniform(0.1, 0.9, 2)
        heading = float(rng.uniform(-math.pi, math.pi))
        return Start(label=f"free near ({u:.2f}, {v:.2f})", heading_rad=heading,
                     free_xy=(float(u), float(v)))
