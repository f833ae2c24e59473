"""Geometry and limits of the simulated robots.

:data:`THYMIO2_IR` is the Thymio II of the IR arenas, shaped as Enki's Thymio2 model (its
``Thymio2.cpp``): a front arc of radius 80 mm about the wheel axle's midpoint, over 43.4 deg
either side (the body is 110 mm wide), and a flat back 30 mm behind the axle, so that its IR
sensors (:mod:`sim_backend.thymio_ir`) sit on its edge as on the robot, and it turns about its
axle. :data:`THYMIO2`, the round Thymio of the camera and corridor scenarios, keeps its older
geometry so that their recorded figures stay valid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class RobotSpec:
    """A differential-drive robot.

    Attributes:
        name: model name.
        wheel_base_m: distance between the wheels' contact points, m.
        max_speed_mps: wheel speed for a normalised command of 1.0, m/s.
        radius_m: radius of the round body, m; with an ``outline_m``, the radius of the circle
            about the axle's midpoint that holds the outline.
        mass_kg: mass, kg.
        outline_m: the body as a convex polygon, (x m forward, y m to the left) of the axle's
            midpoint, counter-clockwise; empty: a disc of ``radius_m`` centred on the axle.
    """

    name: str
    wheel_base_m: float
    max_speed_mps: float
    radius_m: float
    mass_kg: float
    outline_m: tuple[tuple[float, float], ...] = ()

    def twist(self, left: float, right: float) -> tuple[float, float]:
        """Forward speed (m/s) and turn rate (rad/s, CCW) for normalised wheel speeds."""
        vl, vr = left * self.max_speed_mps, right * self.max_speed_mps
        return (vl + vr) / 2.0, (vr - vl) / self.wheel_base_m


def _thymio_outline(points: int = 11) -> tuple[tuple[float, float], ...]:
    """Enki's Thymio2 hull: ``points`` on the front arc (radius 80 mm, to 55 mm either side of
    the axis), then the two back corners 30 mm behind the axle."""
    radius, half_width, back = 0.08, 0.055, 0.03
    reach = math.asin(half_width / radius)
    arc = tuple((radius * math.cos(a), radius * math.sin(a))
                for a in (-reach + 2 * reach * k / (points - 1) for k in range(points)))
    return (*arc, (-back, half_width), (-back, -half_width))


THYMIO2 = RobotSpec("thymio2", wheel_base_m=0.095, max_speed_mps=0.20, radius_m=0.055, mass_kg=0.27)
THYMIO2_IR = RobotSpec("thymio2", wheel_base_m=0.0935, max_speed_mps=0.20, radius_m=0.08,
                       mass_kg=0.27, outline_m=_thymio_outline())
"""The Thymio II with IR sensors: 110 mm x 110 mm, wheels 93.5 mm apart, 0.2 m/s at a command of
1.0 (``motor.*.target`` 500)."""
KHEPERA2 = RobotSpec(
    "khepera2", wheel_base_m=0.053, max_speed_mps=0.08, radius_m=0.0275, mass_kg=0.08
)
