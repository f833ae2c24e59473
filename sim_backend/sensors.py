"""Simulated IR proximity sensors of the Khepera II (its eight; the Thymio's: thymio_ir.py).

Each sensor sits on the body's edge at ``angle`` (rad, CCW from the robot's forward direction) and
looks outward along it. It sees the nearest wall or obstacle within its cone: along ``rays`` rays
spread over the cone, or a shape's nearest point when that lies inside the cone (so thin pins do
not hide between rays); the distance ``d`` from the body's edge gives the reading, in the robot's
10-bit units (the cone is KiKS's, 120 deg seen by seven rays: its model of the real sensors'
field of view, fitted to a real Khepera's readings; narrower cones leave 8 mm pins 10-16 mm
from the body, between two sensors, unseen)::

    v(d) = baseline + (1023 - baseline) * clip((range - d) / (range - saturation), 0, 1) ** 2

1023 up to ``saturation_m`` (5 mm), falling to the ambient ``baseline`` at ``range_m`` (50 mm),
plus Gaussian noise (``noise_std`` units), rounded and clipped to 0..1023, as the serial Khepera
driver reports them. Sensor order is the Khepera's: 0 left (90 deg), 1 front-left (45), 2 and 3
front (10, -10), 4 front-right (-45), 5 right (-90), 6 and 7 rear (-170, 170): the seed's s1..s8.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_backend.world import ROBOT_FILTER, World

KHEPERA_ANGLES_DEG = (90.0, 45.0, 10.0, -10.0, -45.0, -90.0, -170.0, 170.0)
FULL_SCALE = 1023


@dataclass(frozen=True)
class IRSpec:
    """The IR ring.

    Attributes:
        angles_deg: direction of each sensor, deg CCW from forward.
        range_m: distance beyond which a sensor reads its baseline, m.
        saturation_m: distance within which it reads full scale, m.
        cone_deg: full width of a sensor's cone, deg.
        rays: rays cast per sensor over the cone (odd: one straight ahead).
        baseline: reading with nothing in range, 10-bit units.
        noise_std: Gaussian noise on each reading, 10-bit units.
    """

    angles_deg: tuple[float, ...] = KHEPERA_ANGLES_DEG
    range_m: float = 0.05
    saturation_m: float = 0.005
    cone_deg: float = 120.0
    rays: int = 7
    baseline: float = 20.0
    noise_std: float = 8.0

    def make(self, world: World, *, seed: int = 0) -> IRRing:
        """The ring of the robot in ``world``, its noise seeded with ``seed``."""
        return IRRing(world, self, seed=seed)


class IRRing:
    """Reads the IR ring of the robot in ``world``; noise from its own seeded generator."""

    def __init__(self, world: World, spec: IRSpec = IRSpec(), *, seed: int = 0) -> None:
        self.world, self.spec = world, spec
        angles = np.radians(spec.angles_deg)
        spread = np.radians(np.linspace(-spec.cone_deg / 2, spec.cone_deg / 2, spec.rays))
        self._rays = (angles[:, None] + spread[None, :]).ravel()  # (sensors * rays,)
        self._sensor_of_ray = np.repeat(np.arange(len(angles)), spec.rays)
        self._mount = np.repeat(angles, spec.rays)
        self._angles = angles
        self.rng = np.random.default_rng(seed)

    def reseed(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def distances(self) -> np.ndarray:
        """Distance from the body's edge to the nearest thing each sensor sees, m (inf: none
        within range)."""
        x, y, heading = self.world.pose
        r, reach = self.world.robot.radius_m, self.spec.range_m
        nearest = np.full(len(self.spec.angles_deg), math.inf)
        for k, (mount, ray) in enumerate(zip(self._mount, self._rays, strict=True)):
            sx, sy = x + r * math.cos(heading + mount), y + r * math.sin(heading + mount)
            ex, ey = sx + reach * math.cos(heading + ray), sy + reach * math.sin(heading + ray)
            hit = self.world.space.segment_query_first((sx, sy), (ex, ey), 0.0, ROBOT_FILTER)
            if hit is not None:
                i = self._sensor_of_ray[k]
                nearest[i] = min(nearest[i], hit.alpha * reach)
        # thin things (8 mm pins) fall between rays: also take each shape's nearest point when
        # it lies inside the cone
        half = math.radians(self.spec.cone_deg) / 2
        for i, mount in enumerate(self._angles):
            sx, sy = x + r * math.cos(heading + mount), y + r * math.sin(heading + mount)
            for q in self.world.space.point_query((sx, sy), reach, ROBOT_FILTER):
                px, py = q.point
                bearing = math.atan2(py - sy, px - sx) - (heading + mount)
                if abs(math.remainder(bearing, math.tau)) <= half:
                    nearest[i] = min(nearest[i], max(0.0, q.distance))
        return nearest

    def read(self) -> tuple[float, ...]:
        """One noisy reading per sensor, 10-bit units (integers as floats), in 0..1023."""
        s = self.spec
        d = self.distances()
        closeness = np.clip((s.range_m - d) / (s.range_m - s.saturation_m), 0.0, 1.0) ** 2
        v = s.baseline + (FULL_SCALE - s.baseline) * closeness
        v = v + s.noise_std * self.rng.standard_normal(len(v))
        return tuple(float(x) for x in np.clip(np.round(v), 0, FULL_SCALE))

    def ground(self) -> tuple[float, ...]:
        """The Khepera has no ground sensors: ``()``."""
        return ()
