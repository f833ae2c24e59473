"""What an upward camera on the robot sees: coloured discs on a flat ceiling, as I420 frames.

Geometry: pose = (x m, y m, heading rad), heading counter-clockwise from world +x. The camera sits
at the robot's centre looking straight up; image row 0 is the robot's forward direction and +u
(image right) the robot's right. Pixel (u, v) (pixel centres at integer coordinates, origin
top-left) sees the ceiling point
``pos + forward * (-(v - cy) / fy * h) + right * ((u - cx) / fx * h)``
with forward = (cos heading, sin heading), right = (sin heading, -cos heading) and h the ceiling
height above the lens. Seen from below, a disc is an axis-aligned ellipse with semi-axes
``r fx / h`` and ``r fy / h`` pixels, whatever the heading.

Rendering: discs over a flat background with anti-aliased edges (pixel coverage from the signed
distance to the edge, a linear ramp one pixel wide: the pixel-square area coverage to first order,
so centroids are sub-pixel honest), then the lighting (gain and gradient multiply the RGB, which
saturates at 255), then BT.601 studio-swing YUV with OpenCV's ``COLOR_BGR2YUV_I420`` coefficients,
U and V averaged over each 2x2 block (a camera ISP's box filter; OpenCV itself keeps the top-left
pixel), then Gaussian noise on Y, U and V from the renderer's own seeded noise bank.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from robotctl.errors import ConfigError

# RGB (0..255) -> Y, U, V rows; the offsets 16, 128, 128 are added after. OpenCV's I420 values.
_RGB_TO_YUV = np.array([
    [0.257, 0.504, 0.098],
    [-0.148, -0.291, 0.439],
    [0.439, -0.368, -0.071],
], dtype=np.float32)
_YUV_OFFSET = np.array([16.0, 128.0, 128.0], dtype=np.float32)
_NOISE_BANK_FRAMES = 4  # the noise bank holds this many frames' worth of unit Gaussian draws
_LIGHTING_CACHE = 8     # backgrounds kept for this many distinct Lighting values


@dataclass(frozen=True)
class CeilingPatch:
    """A coloured disc on the ceiling.

    Attributes:
        name: colour name, e.g. ``"red"``; unique within a renderer.
        centre_m: world (x, y) of the disc centre, m.
        radius_m: disc radius, m (> 0).
        rgb: sRGB colour under unit illumination, each 0..255.
    """

    name: str
    centre_m: tuple[float, float]
    radius_m: float
    rgb: tuple[int, int, int]


@dataclass(frozen=True)
class PinholeCamera:
    """An upward pinhole camera without distortion (defaults: Pi camera module V1 at QVGA).

    Attributes:
        width, height: image size, pixels (even, > 0).
        hfov_deg, vfov_deg: horizontal and vertical field of view, degrees (0..180).
        ceiling_height_m: ceiling above the lens, m (> 0).
    """

    width: int = 320
    height: int = 240
    hfov_deg: float = 53.5
    vfov_deg: float = 41.4
    ceiling_height_m: float = 2.0

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0 or self.width % 2 or self.height % 2:
            raise ConfigError(
                f"camera size must be even and positive, got {self.width}x{self.height}"
            )
        if not (0 < self.hfov_deg < 180 and 0 < self.vfov_deg < 180):
            raise ConfigError(
                "camera field of view must be in (0, 180) degrees, "
                f"got {self.hfov_deg}, {self.vfov_deg}"
            )
        if not self.ceiling_height_m > 0:
            raise ConfigError(f"ceiling height must be > 0 m, got {self.ceiling_height_m}")

    @property
    def fx(self) -> float:
        """Horizontal focal length, pixels."""
        return (self.width / 2) / math.tan(math.radians(self.hfov_deg) / 2)

    @property
    def fy(self) -> float:
        """Vertical focal length, pixels."""
        return (self.height / 2) / math.tan(math.radians(self.vfov_deg) / 2)

    @property
    def cx(self) -> float:
        """Column of the optical axis, pixels: (W - 1) / 2."""
        return (self.width - 1) / 2

    @property
    def cy(self) -> float:
        """Row of the optical axis, pixels: (H - 1) / 2."""
        return (self.height - 1) / 2

    def project(self, pose: tuple[float, float, float], point_m: tuple[float, float]
                ) -> tuple[float, float]:
        """Pixel (u, v) where ceiling point ``point_m`` (x m, y m) appears; may be off the image.

        Numpy arrays for the point's coordinates give arrays.
        """
        x, y, heading = pose
        c, s = math.cos(heading), math.sin(heading)
        dx, dy = point_m[0] - x, point_m[1] - y
        forward, right = dx * c + dy * s, dx * s - dy * c
        h = self.ceiling_height_m
        return self.cx + right / h * self.fx, self.cy - forward / h * self.fy

    def unproject(self, pose: tuple[float, float, float], u: float | np.ndarray,
                  v: float | np.ndarray) -> tuple[float | np.ndarray, float | np.ndarray]:
        """World (x m, y m) of the ceiling point seen at pixel (u, v); vectorised over arrays."""
        x, y, heading = pose
        c, s = math.cos(heading), math.sin(heading)
        h = self.ceiling_height_m
        forward = -(np.asarray(v) - self.cy) / self.fy * h
        right = (np.asarray(u) - self.cx) / self.fx * h
        return x + forward * c + right * s, y + forward * s - right * c


@dataclass(frozen=True)
class Lighting:
    """Illumination of one frame.

    Attributes:
        gain: overall brightness multiplier (> 0).
        gradient: relative brightness change across the image (width, height): the factor at a
            pixel is ``gain * (1 + gx * (u - cx) / (W - 1) + gy * (v - cy) / (H - 1))``, so 0.3
            means +-15% edge to edge (positive: brighter to the right / bottom).
        noise_std: Gaussian sensor noise, grey levels, on Y, U and V (>= 0).
    """

    gain: float = 1.0
    gradient: tuple[float, float] = (0.0, 0.0)
    noise_std: float = 2.0

    def __post_init__(self) -> None:
        gx, gy = self.gradient
        if not (self.gain > 0 and abs(gx) + abs(gy) < 2 and self.noise_std >= 0):
            raise ConfigError(
                f"lighting needs gain > 0, |gx| + |gy| < 2 and noise_std >= 0, got {self}"
            )


class CeilingRenderer:
    """Renders I420 frames of the ceiling seen by ``camera`` from a robot pose.

    Each :meth:`render` copies a cached background for the lighting, paints only the patches'
    bounding boxes and adds noise read at a random offset from a noise bank drawn once from
    ``seed``: the same seed and the same calls give the same frames.
    """

    def __init__(self, camera: PinholeCamera, patches: Sequence[CeilingPatch], *,
                 background_rgb: tuple[int, int, int] = (200, 200, 195),
                 lighting: Lighting = Lighting(), seed: int = 0) -> None:
        names = [p.name for p in patches]
        if len(set(names)) != len(names):
            raise ConfigError(f"ceiling patches need unique names, got {names}")
        for p in (*patches, CeilingPatch("background", (0.0, 0.0), 1.0, background_rgb)):
            if not p.radius_m > 0 or len(p.rgb) != 3 or not all(0 <= c <= 255 for c in p.rgb):
                raise ConfigError(f"ceiling patch {p.name!r}: needs radius > 0 and rgb in 0..255")
        self.camera = camera
        self.patches = tuple(patches)
        self.background_rgb = np.asarray(background_rgb, dtype=np.float32)
        self.lighting = lighting
        self._rng = np.random.default_rng(seed)
        w, h = camera.width, camera.height
        self._size = w * h * 3 // 2
        self._unit_noise = self._rng.standard_normal(_NOISE_BANK_FRAMES * self._size,
                                                     dtype=np.float32)
        self._noise: dict[float, np.ndarray] = {}
        self._backgrounds: dict[Lighting, tuple[np.ndarray, np.ndarray]] = {}
        self._u = np.arange(w, dtype=np.float32)
        self._v = np.arange(h, dtype=np.float32)

    # -- public -----------------------------------------------------------------------------
    def reseed(self, seed: int) -> None:
        """Restart the noise offsets from ``seed`` (the bank stays): per-episode noise streams."""
        self._rng = np.random.default_rng(seed)

    def render(self, pose: tuple[float, float, float], lighting: Lighting | None = None, *,
               rng: np.random.Generator | None = None) -> np.ndarray:
        """``(H*3//2, W)`` uint8 I420 frame of the ceiling seen from ``pose``; the noise offset
        is drawn from ``rng`` when given (the renderer's own stream is then left untouched)."""
        lighting = self.lighting if lighting is None else lighting
        frame = self._clean(pose, lighting)
        if lighting.noise_std > 0:
            noise = self._noise_bank(lighting.noise_std)
            rng = self._rng if rng is None else rng
            start = int(rng.integers(0, len(noise) - self._size + 1))
            noisy = frame.astype(np.int16)
            noisy += noise[start : start + self._size].reshape(frame.shape)
            np.clip(noisy, 0, 255, out=noisy)
            frame = noisy.astype(np.uint8)
        return frame

    def true_centres(self, pose: tuple[float, float, float]) -> dict[str, tuple[float, float]]:
        """Projected disc centres (u, v), pixels, of every patch (off-image ones included)."""
        return {p.name: self.camera.project(pose, p.centre_m) for p in self.patches}

    def poses_in_view(
        self, n: int, rng: np.random.Generator, *, around: tuple[float, float],
        spread_m: float = 0.25, margin_px: float = 3.0,
    ) -> list[tuple[float, float, float]]:
        """``n`` random poses within ``spread_m`` of ``around`` (any heading) from which every
        patch lies wholly inside the image, ``margin_px`` clear of its border."""
        cam = self.camera
        out: list[tuple[float, float, float]] = []
        while len(out) < n:
            pose = (around[0] + rng.uniform(-spread_m, spread_m),
                    around[1] + rng.uniform(-spread_m, spread_m), rng.uniform(-math.pi, math.pi))
            if all(
                r < u < cam.width - 1 - r and r < v < cam.height - 1 - r
                for p in self.patches
                for (u, v), r in [(cam.project(pose, p.centre_m),
                                   p.radius_m * max(cam.fx, cam.fy) / cam.ceiling_height_m
                                   + margin_px)]
            ):
                out.append(pose)
        return out

    def sample_patches(self, pose: tuple[float, float, float], lighting: Lighting | None = None,
                       margin_px: float = 1.5) -> dict[str, np.ndarray]:
        """``(N, 3)`` uint8 (Y, U, V) samples of the chroma pixels well inside each visible patch.

        A sample is a chroma-resolution pixel: U, V and the rounded mean of its 2x2 Y block (as
        ``robotctl.vision.colour.chroma_pixels`` reads frames). A chroma pixel is taken when its
        whole 2x2 block lies ``margin_px`` full-resolution pixels inside the disc's edge.
        Patches without such pixels are left out.
        """
        frame = self.render(pose, lighting)
        cam = self.camera
        w, h = cam.width, cam.height
        y = frame[:h].astype(np.uint16)
        y_mean = (y[0::2, 0::2] + y[0::2, 1::2] + y[1::2, 0::2] + y[1::2, 1::2] + 2) >> 2
        flat = frame.reshape(-1)
        n = w * h // 4
        u = flat[w * h : w * h + n].reshape(h // 2, w // 2)
        v = flat[w * h + n :].reshape(h // 2, w // 2)
        # a block's centre is at 2i + 0.5; its corners lie within 1 px of it along each axis
        bu = self._u[0::2] + 0.5
        bv = self._v[0::2] + 0.5
        out = {}
        for p in self.patches:
            uc, vc = cam.project(pose, p.centre_m)
            a, b = self._semi_axes(p)
            du = np.abs(bu - uc) + 1.0 + margin_px
            dv = np.abs(bv - vc) + 1.0 + margin_px
            inside = (dv[:, None] / b) ** 2 + (du[None, :] / a) ** 2 <= 1.0
            if inside.any():
                out[p.name] = np.stack([y_mean[inside], u[inside], v[inside]], axis=1).astype(
                    np.uint8
                )
        return out

    # -- inside -----------------------------------------------------------------------------
    def _semi_axes(self, patch: CeilingPatch) -> tuple[float, float]:
        cam = self.camera
        return (patch.radius_m * cam.fx / cam.ceiling_height_m,
                patch.radius_m * cam.fy / cam.ceiling_height_m)

    def _noise_bank(self, std: float) -> np.ndarray:
        bank = self._noise.get(std)
        if bank is None:
            bank = np.rint(self._unit_noise * std).astype(np.int16)
            self._noise = {std: bank}  # one bank at a time: a run uses one noise level
        return bank

    def _illumination(self, lighting: Lighting) -> np.ndarray:
        cam = self.camera
        gx, gy = lighting.gradient
        fu = gx * (self._u - cam.cx) / (cam.width - 1)
        fv = gy * (self._v - cam.cy) / (cam.height - 1)
        return lighting.gain * (1.0 + fv[:, None] + fu[None, :])

    def _background(self, lighting: Lighting) -> tuple[np.ndarray, np.ndarray]:
        """(illumination (H, W) float32, clean background I420 frame) for ``lighting``."""
        cached = self._backgrounds.get(lighting)
        if cached is None:
            illum = self._illumination(lighting).astype(np.float32)
            rgb = np.broadcast_to(self.background_rgb, (*illum.shape, 3))
            frame = np.empty((self._size // self.camera.width, self.camera.width), np.uint8)
            self._paint(frame, illum, rgb, 0, 0)
            if len(self._backgrounds) >= _LIGHTING_CACHE:
                self._backgrounds.pop(next(iter(self._backgrounds)))
            cached = self._backgrounds[lighting] = (illum, frame)
        return cached

    def _paint(self, frame: np.ndarray, illum: np.ndarray, rgb: np.ndarray, u0: int, v0: int
               ) -> None:
        """Light ``rgb`` (h, w, 3) and write it as YUV into ``frame`` at even (u0, v0)."""
        h, w = rgb.shape[:2]
        lit = rgb * illum[v0 : v0 + h, u0 : u0 + w, None]
        np.clip(lit, 0.0, 255.0, out=lit)
        width, height = self.camera.width, self.camera.height
        frame[v0 : v0 + h, u0 : u0 + w] = np.rint(lit @ _RGB_TO_YUV[0] + _YUV_OFFSET[0])
        block = lit[0::2, 0::2] + lit[0::2, 1::2]
        block += lit[1::2, 0::2]
        block += lit[1::2, 1::2]
        block *= 0.25
        uv = np.rint(block @ _RGB_TO_YUV[1:].T + _YUV_OFFSET[1:])
        flat = frame.reshape(-1)
        n = width * height // 4
        planes = (flat[width * height : width * height + n], flat[width * height + n :])
        for k, plane in enumerate(planes):
            plane.reshape(height // 2, width // 2)[v0 // 2 : (v0 + h) // 2,
                                                   u0 // 2 : (u0 + w) // 2] = uv[..., k]

    def _clean(self, pose: tuple[float, float, float], lighting: Lighting) -> np.ndarray:
        illum, background = self._background(lighting)
        frame = background.copy()
        cam = self.camera
        boxes = []
        for p in self.patches:
            uc, vc = cam.project(pose, p.centre_m)
            a, b = self._semi_axes(p)
            u0 = max(0, (math.floor(uc - a) - 2) & ~1)
            v0 = max(0, (math.floor(vc - b) - 2) & ~1)
            u1 = min(cam.width, (math.ceil(uc + a) + 3) & ~1)
            v1 = min(cam.height, (math.ceil(vc + b) + 3) & ~1)
            boxes.append((p, uc, vc, a, b, u0, v0, u1, v1))
        for _, _, _, _, _, u0, v0, u1, v1 in boxes:
            if u1 <= u0 or v1 <= v0:
                continue
            rgb = np.empty((v1 - v0, u1 - u0, 3), np.float32)
            rgb[:] = self.background_rgb
            # paint every patch whose box meets this one, in order, so overlaps agree
            for p, uc, vc, a, b, pu0, pv0, pu1, pv1 in boxes:
                if pu0 < u1 and u0 < pu1 and pv0 < v1 and v0 < pv1:
                    cover = _coverage(self._u[u0:u1] - uc, self._v[v0:v1] - vc, a, b)
                    rgb += cover[..., None] * (np.asarray(p.rgb, np.float32) - rgb)
            self._paint(frame, illum, rgb, u0, v0)
        return frame


def _coverage(du: np.ndarray, dv: np.ndarray, a: float, b: float) -> np.ndarray:
    """Fraction (0..1) of each pixel inside the ellipse ``(du/a)^2 + (dv/b)^2 <= 1``.

    ``du`` (w,) and ``dv`` (h,) are pixel-centre offsets from the centre; the signed distance to
    the edge is ``(g - 1) / |grad g|`` with ``g`` the normalised radius, and the coverage ramps
    linearly from 1 to 0 as that distance goes from -0.5 to +0.5 px.
    """
    x = du[None, :] / a
    y = dv[:, None] / b
    r2 = x * x + y * y
    # |grad g| = sqrt((x/a)^2 + (y/b)^2) / g; at the very centre any finite value will do
    k = np.sqrt(np.divide((x / a) ** 2 + (y / b) ** 2, r2, out=np.full_like(r2, 1.0 / (a * b)),
                          where=r2 > 0))
    sd = (np.sqrt(r2) - 1.0) / k
    return np.clip(0.5 - sd, 0.0, 1.0)
