"""The classifier's pixel and colour space: camera (Y, U, V) -> HSV, one Gaussian model per colour.

Pixels are taken at chroma resolution, where U and V live in I420: chroma pixel ``(i, j)`` (row,
column) pairs ``U[i, j]`` and ``V[i, j]`` with the mean of ``Y[2i:2i+2, 2j:2j+2]`` rounded half up,
``(sum + 2) >> 2``, so one pixel is three uint8 values (:func:`chroma_pixels`).

YUV is BT.601 with studio swing (Y 16..235, U/V 16..240), the convention of OpenCV's
``COLOR_BGR2YUV_I420`` (and of ``sim_backend.camera``). HSV: hue an angle in radians [0, 2 pi)
(the hexcone hue, red at 0), saturation and value in [0, 1].

A colour is a Gaussian in HSV with a circular hue. The hue residual of a pixel is the signed
chord ``2 sin(wrap(h - h_mean) / 2)``, wrapped into (-pi, pi]: its square is
``2 (1 - cos(h - h_mean))``, twice the circular distance of the seed's eq. (30), and for small
differences it is the angle difference in radians. The residual vector
``(chord, s - s_mean, v - v_mean)`` enters an ordinary Mahalanobis distance with the covariance of
the calibration residuals (so hue may correlate with saturation or value); the mean hue is the
circular mean. Each residual's standard deviation is floored (``min_std``), see
:data:`DEFAULT_MIN_STD`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from drivers.base import Frame
from robotctl.errors import CalibrationError

#: RGB (0..255) -> (Y, U, V) - (16, 128, 128); the coefficients OpenCV uses for I420.
RGB_TO_YUV = np.array([
    [0.257, 0.504, 0.098],
    [-0.148, -0.291, 0.439],
    [0.439, -0.368, -0.071],
])
YUV_OFFSET = np.array([16.0, 128.0, 128.0])
YUV_TO_RGB = np.linalg.inv(RGB_TO_YUV)

#: Fewest samples a colour may be fitted from.
MIN_SAMPLES = 20
#: Smallest standard deviation per HSV residual: hue chord (~rad, 0.06 ~ 3.4 deg), saturation,
#: value. It keeps the covariance invertible for very uniform samples and covers what a few
#: calibration images cannot show: hue and saturation get noisier in dim light, and the value
#: floor is wide because brightness changes with lighting far more than hue and saturation do (a
#: gain multiplies R, G and B and leaves H and S unchanged). With it, a classifier calibrated at
#: gains 0.9..1.1 finds patches under gains 0.75 and 1.25 with a +-15% gradient (see
#: tests/test_colour_classifier.py).
DEFAULT_MIN_STD = (0.06, 0.06, 0.12)


def chroma_pixels(frame: np.ndarray | Frame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ``(H/2, W/2)`` uint8 planes Y (2x2 mean, rounded), U and V of an I420 frame.

    Raises:
        CalibrationError: ``frame`` is not a ``(H*3//2, W)`` uint8 array with even H and W.
    """
    data = frame.data if isinstance(frame, Frame) else np.asarray(frame)
    if (data.dtype != np.uint8 or data.ndim != 2 or data.size == 0 or data.shape[0] % 3
            or data.shape[1] % 2):
        raise CalibrationError(
            f"expected an I420 frame, a (H*3//2, W) uint8 array with even H and W, "
            f"got {data.dtype} {data.shape}"
        )
    h, w = data.shape[0] * 2 // 3, data.shape[1]
    flat = data.reshape(-1)
    n = h * w // 4
    u = flat[h * w : h * w + n].reshape(h // 2, w // 2)
    v = flat[h * w + n :].reshape(h // 2, w // 2)
    # a 2x area downscale is the 2x2 mean rounded half up, (sum + 2) >> 2
    y = cv2.resize(data[:h], (w // 2, h // 2), interpolation=cv2.INTER_AREA)
    return y, u, v


def yuv_to_hsv(yuv: np.ndarray) -> np.ndarray:
    """HSV ``(..., 3)`` (hue rad [0, 2 pi), s, v in [0, 1]) of camera YUV ``(..., 3)`` (0..255).

    RGB out of the 0..255 range (YUV values no RGB colour produces) is clipped first.
    """
    rgb = (np.asarray(yuv, dtype=np.float64) - YUV_OFFSET) @ YUV_TO_RGB.T
    rgb = np.clip(rgb, 0.0, 255.0) / 255.0
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    mx, mn = rgb.max(axis=-1), rgb.min(axis=-1)
    c = mx - mn
    safe = np.where(c > 0, c, 1.0)
    hue_sector = np.where(
        mx == r,
        ((g - b) / safe) % 6.0,
        np.where(mx == g, (b - r) / safe + 2.0, (r - g) / safe + 4.0),
    )
    hue = np.where(c > 0, hue_sector * (np.pi / 3.0), 0.0)
    sat = np.where(mx > 0, c / np.where(mx > 0, mx, 1.0), 0.0)
    return np.stack([hue, sat, mx], axis=-1)


def hue_chord(hue: np.ndarray, mean_hue: float) -> np.ndarray:
    """Signed chord ``2 sin(wrap(hue - mean_hue) / 2)``, squared ``2 (1 - cos(difference))``."""
    diff = (np.asarray(hue) - mean_hue + np.pi) % (2.0 * np.pi) - np.pi
    return 2.0 * np.sin(diff / 2.0)


def check_samples(name: str, samples: np.ndarray) -> np.ndarray:
    """``samples`` as a float ``(N, 3)`` array of YUV in [0, 255], N >= MIN_SAMPLES, else raise."""
    try:
        arr = np.asarray(samples, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise CalibrationError(f"colour {name!r}: samples are not numeric ({e})") from e
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise CalibrationError(f"colour {name!r}: samples must be (N, 3) Y, U, V, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise CalibrationError(f"colour {name!r}: samples contain NaN or infinity")
    if arr.size and (arr.min() < 0 or arr.max() > 255):
        raise CalibrationError(f"colour {name!r}: samples must lie in [0, 255]")
    if len(arr) < MIN_SAMPLES:
        raise CalibrationError(
            f"colour {name!r}: {len(arr)} samples, at least {MIN_SAMPLES} are needed"
        )
    return arr


@dataclass(frozen=True)
class ColourModel:
    """One colour: mean ``(hue rad, s, v)`` and covariance of the residuals ``(chord, ds, dv)``."""

    name: str
    mean: tuple[float, float, float]
    cov: tuple[tuple[float, float, float], ...]

    def __post_init__(self) -> None:
        cov = np.asarray(self.cov, dtype=np.float64)
        if len(self.mean) != 3 or cov.shape != (3, 3) or not np.allclose(cov, cov.T):
            raise CalibrationError(
                f"colour {self.name!r}: needs a 3-vector mean and a symmetric 3x3 covariance"
            )
        try:
            np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            raise CalibrationError(
                f"colour {self.name!r}: covariance is not positive definite"
            ) from None

    @classmethod
    def fit(cls, name: str, samples: np.ndarray,
            min_std: Sequence[float] = DEFAULT_MIN_STD) -> ColourModel:
        """Fit a colour to ``samples`` ``(N, 3)`` camera Y, U, V.

        ``min_std`` floors the standard deviation of each residual: where the samples show less,
        the covariance's diagonal entry is raised to ``min_std ** 2``.

        Raises:
            CalibrationError: too few samples, wrong shape, values outside [0, 255] or not finite.
        """
        hsv = yuv_to_hsv(check_samples(name, samples))
        mean_hue = float(np.arctan2(np.sin(hsv[:, 0]).mean(), np.cos(hsv[:, 0]).mean())) % (
            2.0 * np.pi
        )
        mean = (mean_hue, float(hsv[:, 1].mean()), float(hsv[:, 2].mean()))
        res = np.stack([hue_chord(hsv[:, 0], mean_hue), hsv[:, 1] - mean[1], hsv[:, 2] - mean[2]],
                       axis=1)
        cov = np.cov(res, rowvar=False)
        floor = np.asarray(min_std, dtype=np.float64) ** 2
        if floor.shape != (3,) or not np.isfinite(floor).all() or (floor <= 0).any():
            raise CalibrationError(f"colour {name!r}: min_std must be 3 positive numbers")
        cov[np.diag_indices(3)] = np.maximum(np.diag(cov), floor)
        return cls(name, mean, tuple(tuple(float(x) for x in row) for row in cov))

    def distance(self, hsv: np.ndarray) -> np.ndarray:
        """Mahalanobis distance (not squared) of each HSV row ``(..., 3)`` to this colour."""
        hsv = np.asarray(hsv, dtype=np.float64)
        res = np.stack([hue_chord(hsv[..., 0], self.mean[0]), hsv[..., 1] - self.mean[1],
                        hsv[..., 2] - self.mean[2]], axis=-1)
        inv = np.linalg.inv(np.asarray(self.cov))
        return np.sqrt(np.maximum(np.einsum("...i,ij,...j->...", res, inv, res), 0.0))
