"""Geometry and limits of the simulated robots."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RobotSpec:
    """A differential-drive robot.

    Attributes:
        name: model name.
        wheel_base_m: distance between the wheels' contact points, m.
        max_speed_mps: wheel speed for a normalised command of 1.0, m/s.
        radius_m: radius of the (round) body, m.
        mass_kg: mass, kg.
    """

    name: str
    wheel_base_m: float
    max_speed_mps: float
    radius_m: float
    mass_kg: float

    def twist(self, left: float, right: float) -> tuple[float, float]:
        """Forward speed (m/s) and turn rate (rad/s, CCW) for normalised wheel speeds."""
        vl, vr = left * self.max_speed_mps, right * self.max_speed_mps
        return (vl + vr) / 2.0, (vr - vl) / self.wheel_base_m


THYMIO2 = RobotSpec("thymio2", wheel_base_m=0.095, max_speed_mps=0.20, radius_m=0.055, mass_kg=0.27)
KHEPERA2 = RobotSpec(
    "khepera2", wheel_base_m=0.053, max_speed_mps=0.08, radius_m=0.0275, mass_kg=0.08
)
