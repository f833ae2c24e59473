"""A planar laser range finder (a SICK LMS 200's 180 readings over 180 degrees) for the world.

Every static wall and obstacle of the world is a pymunk segment; a scan casts ``rays`` rays
from the robot's centre against all of them at once (numpy, one vectorised intersection per ray
and segment; 180 pymunk segment queries per read would cost ~1.5 ms, too much for the reads a
move completed by odometry makes). Segment thickness is ignored: rays hit the centre line.
Ray ``i`` looks ``(i + 0.5) * fov / rays`` counter-clockwise from the robot's right, so the
middle rays look straight ahead. Readings beyond ``max_range_m`` (or with nothing in the way)
read ``max_range_m``; Gaussian noise of ``noise_std_m`` is added, then readings are clipped to
[0, max_range_m].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RangeFinder:
    """Scanner geometry and noise.

    Attributes:
        rays: readings per scan, >= 1.
        fov_deg: field of view, degrees, centred on the heading.
        max_range_m: longest reading, m.
        noise_std_m: standard deviation of the reading noise, m.
    """

    rays: int = 180
    fov_deg: float = 180.0
    max_range_m: float = 8.0
    noise_std_m: float = 0.005

    def angles(self) -> np.ndarray:
        """Ray directions relative to the heading, rad (first: the robot's right)."""
        step = math.radians(self.fov_deg) / self.rays
        return -math.radians(self.fov_deg) / 2 + (np.arange(self.rays) + 0.5) * step

    def scan(
        self, segments: np.ndarray, pose: tuple[float, float, float], rng: np.random.Generator
    ) -> np.ndarray:
        """Noisy distances, m, from ``pose`` to the nearest of ``segments`` (N, 4: x0 y0 x1 y1)
        along every ray; shape (rays,)."""
        x, y, heading = pose
        theta = heading + self.angles()
        d = np.stack([np.cos(theta), np.sin(theta)], axis=1)[:, None, :]  # (R, 1, 2)
        a, b = segments[None, :, 0:2], segments[None, :, 2:4]  # (1, N, 2)
        e = b - a
        w = a - np.array([x, y])
        # solve x + t d = a + u e for t (along the ray) and u (along the segment)
        det = d[..., 0] * -e[..., 1] - d[..., 1] * -e[..., 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (w[..., 0] * -e[..., 1] - w[..., 1] * -e[..., 0]) / det
            u = (d[..., 0] * w[..., 1] - d[..., 1] * w[..., 0]) / det
        hit = (np.abs(det) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
        distance = np.where(hit, t, np.inf).min(axis=1) if segments.size else np.full(
            self.rays, np.inf)
        distance = np.minimum(distance, self.max_range_m)
        noisy = distance + self.noise_std_m * rng.standard_normal(self.rays)
        return np.clip(noisy, 0.0, self.max_range_m)
