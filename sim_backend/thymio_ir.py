"""Simulated IR sensors of the Thymio II: seven horizontal proximity sensors and two ground ones.

The model is Enki's (``Thymio2.cpp`` and ``IRSensor.cpp``, the simulator behind asebaplayground),
so that a reading here is what the playground's Thymio reads at the same place. Positions are in
the robot's frame about the wheel axle's midpoint (x forward, y to the left; the body is
:data:`~sim_backend.robots.THYMIO2_IR`), in ``prox.horizontal``'s order::

    index  sensor        position (mm)    aims (deg)
    0      front left    ( 62.0,  48.5)    40
    1      front         ( 75.0,  25.5)    20
    2      front centre  ( 79.5,   0.0)     0
    3      front         ( 75.0, -25.5)   -20
    4      front right   ( 62.0, -48.5)   -40
    5      back left     (-29.5,  29.5)   180
    6      back right    (-29.5, -29.5)   180

Each sensor casts three rays, straight ahead and ``aperture_deg`` (15) either side, up to
``range_m`` (140 mm); a ray that hits something ``x`` m away responds with

    f(x) = m (c - x0^2) / (x^2 - 2 x0 x + c)        (m = 4505, x0 = 0.3 mm, c = 73 cm^2)

(``m`` closer than ``x0``, 0 beyond the range), and a reading is the side rays' responses plus
the centre ray's minus twice its response at ``x / cos(aperture)``: a flat surface square ahead at
``x`` reads exactly f(x) (4448 at 10 mm, 3706 at 40 mm, 1907 at 100 mm, 1512 at 120 mm, 0 beyond
140 mm); a ray that hits nothing adds nothing. Enki's model is kept with its quirks, for the
comparison with the playground: a sensor aimed obliquely at a wall can read less at 80 mm than at
100 mm (its centre ray then still hits, and subtracts, while a side ray has already left the
range). Gaussian noise of ``noise_std`` (2.87) units is added, then the reading is clipped to
0..4505 and rounded, as ``prox.horizontal`` reports integers.

The ground sensors (``prox.ground.delta``, 72 mm ahead and 11.5 mm either side of the axis) see
the arenas' uniform white floor: ``ground_floor`` units plus noise of ``ground_noise_std`` (10),
Enki's ground response to a white floor, 60 + 884 / (1 + exp(-9 (1 - 0.44))) = 938, which
asebaplayground's Thymio reads too (Debian's older python3-enki2 model reads 619 there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_backend.world import ROBOT_FILTER, World

THYMIO_POSITIONS_M = ((0.062, 0.0485), (0.075, 0.0255), (0.0795, 0.0), (0.075, -0.0255),
                      (0.062, -0.0485), (-0.0295, 0.0295), (-0.0295, -0.0295))
THYMIO_ANGLES_RAD = (0.69813, 0.34906, 0.0, -0.34906, -0.69813, math.pi, math.pi)
THYMIO_GROUND_M = ((0.072, 0.0115), (0.072, -0.0115))


@dataclass(frozen=True)
class ThymioIRSpec:
    """The Thymio's IR sensors (Enki's parameters, in metres).

    Attributes:
        positions_m: each horizontal sensor's place, (x m, y m) from the axle's midpoint.
        angles_rad: the direction each one aims, rad CCW from forward.
        range_m: a ray's length, m; nothing farther is seen.
        aperture_deg: angle between the centre ray and each side ray, deg.
        full_scale: the response closer than ``x0_m`` and the largest reading, units (m).
        x0_m: the response curve's x0, m.
        c_m2: the response curve's c, m^2.
        noise_std: Gaussian noise on each proximity reading, units.
        ground_positions_m: the ground sensors' places, (x m, y m) from the axle's midpoint.
        ground_floor: what a ground sensor reads on the arenas' floor, units.
        ground_noise_std: Gaussian noise on each ground reading, units.
    """

    positions_m: tuple[tuple[float, float], ...] = THYMIO_POSITIONS_M
    angles_rad: tuple[float, ...] = THYMIO_ANGLES_RAD
    range_m: float = 0.14
    aperture_deg: float = 15.0
    full_scale: float = 4505.0
    x0_m: float = 0.0003
    c_m2: float = 0.0073
    noise_std: float = 2.87
    ground_positions_m: tuple[tuple[float, float], ...] = THYMIO_GROUND_M
    ground_floor: float = 938.0
    ground_noise_std: float = 10.0

    def response(self, x_m: float) -> float:
        """Enki's response of one ray that hits something ``x_m`` m away, units."""
        if x_m < self.x0_m:
            return self.full_scale
        if x_m > self.range_m:
            return 0.0
        c, x0 = self.c_m2, self.x0_m
        return self.full_scale * (c - x0 * x0) / (x_m * x_m - 2 * x0 * x_m + c)

    def make(self, world: World, *, seed: int = 0) -> ThymioIR:
        """The sensors of the robot in ``world``, their noise seeded with ``seed``."""
        return ThymioIR(world, self, seed=seed)


class ThymioIR:
    """Reads the Thymio's IR sensors in ``world``; noise from its own seeded generator."""

    def __init__(self, world: World, spec: ThymioIRSpec = ThymioIRSpec(), *,
                 seed: int = 0) -> None:
        self.world, self.spec = world, spec
        self.rng = np.random.default_rng(seed)
        self._side = math.radians(spec.aperture_deg)

    def reseed(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def _ray(self, sx: float, sy: float, angle: float) -> float | None:
        """Distance to the first thing along a ray from (sx, sy), m, or None within range."""
        reach = self.spec.range_m
        end = (sx + reach * math.cos(angle), sy + reach * math.sin(angle))
        hit = self.world.space.segment_query_first((sx, sy), end, 0.0, ROBOT_FILTER)
        return None if hit is None else hit.alpha * reach

    def noiseless(self) -> tuple[float, ...]:
        """Each horizontal sensor's response without noise, units (floats in 0..full_scale)."""
        s, x, y, heading = self.spec, *self.world.pose
        c, si = math.cos(heading), math.sin(heading)
        stretch = 1.0 / math.cos(self._side)
        values = []
        for (px, py), aim in zip(s.positions_m, s.angles_rad, strict=True):
            sx, sy = x + c * px - si * py, y + si * px + c * py
            value = 0.0
            for offset in (-self._side, 0.0, self._side):
                d = self._ray(sx, sy, heading + aim + offset)
                if d is None:
                    continue
                value += s.response(d)
                if offset == 0.0:
                    value -= 2 * s.response(d * stretch)
            values.append(value)
        return tuple(values)

    def read(self) -> tuple[float, ...]:
        """``prox.horizontal``: one noisy reading per sensor, integers (as floats) in 0..4505."""
        s = self.spec
        v = np.asarray(self.noiseless()) + s.noise_std * self.rng.standard_normal(
            len(s.positions_m))
        return tuple(float(r) for r in np.round(np.clip(v, 0.0, s.full_scale)))

    def ground(self) -> tuple[float, ...]:
        """``prox.ground.delta``: one noisy reading per ground sensor, integers (as floats)."""
        s = self.spec
        v = s.ground_floor + s.ground_noise_std * self.rng.standard_normal(
            len(s.ground_positions_m))
        return tuple(float(r) for r in np.round(np.clip(v, 0.0, None)))
