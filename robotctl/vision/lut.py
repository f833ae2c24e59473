"""ColourClassifier: per-colour HSV models compiled into a lookup table over camera (Y, U, V).

Classification works at chroma resolution (``H/2 x W/2``, see
:func:`robotctl.vision.colour.chroma_pixels`). The table is indexed by the pixel's (Y, U, V), each
quantised to 6 bits (``value >> 2``: cells of 4 x 4 x 4 grey levels, 2**18 entries of one byte),
and holds the class bits: bit ``i`` set when the pixel is within ``threshold`` (Mahalanobis
distance) of colour ``names[i]``. Tolerance: the table's answer for a pixel is exactly the direct
rule (:meth:`ColourClassifier.classify_exact`) evaluated at the representative of its cell,
``4 * (value >> 2) + 1.5`` per channel, so it differs from the rule at the pixel's own value only
in cells that a decision boundary crosses. :meth:`classify` is table look-ups only.

Centroids and chroma siting. :meth:`ColourClassifier.centroids` reports full-resolution pixel
coordinates with pixel ``u``'s centre at ``u`` (origin the top-left pixel's centre; what
``robotctl.tasks.centre`` normalises as ``(u + 0.5) / W``). A chroma pixel ``(i, j)`` is counted
at ``(2j + 0.5, 2i + 0.5)``, the centre of the 2x2 block it covers. That is right for chroma sited
the way cameras produce it, each U/V sample the mean (or a centred filter) of its 2x2 block, as
``sim_backend.camera`` renders too: over all sub-pixel positions of a shape its centroid is
unbiased, within one chroma pixel at worst (tests/test_centroid_siting.py). OpenCV's
``cvtColor(..., COLOR_BGR2YUV_I420)`` instead keeps the top-left pixel of each block (measured
with OpenCV 5.1); its luma stays full resolution and is averaged here, so a chroma pixel then
answers for a point between the block's top-left pixel and its centre, and centroids of such frames
lie right and down of the truth by 0 to 0.5 px in each axis: 0.5 px for a colour of the same
luma as its surround, about 0.25 px for a dark red on light grey, so no constant corrects it.
Frames made with OpenCV for tests or benches should average the chroma of each block themselves.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from drivers.base import Frame
from robotctl.common.atomic_files import load_npz, save_npz
from robotctl.errors import CalibrationError, CheckpointError
from robotctl.vision.colour import DEFAULT_MIN_STD, ColourModel, chroma_pixels, yuv_to_hsv

KIND = "colour-classifier"
MAX_COLOURS = 8
QUANT_BITS = 6  # per channel
_SHIFT = 8 - QUANT_BITS
_CELLS = 1 << QUANT_BITS


def cell_representatives(yuv: np.ndarray) -> np.ndarray:
    """The representative value of the table cell of each camera (Y, U, V) row ``(..., 3)``."""
    q = np.asarray(yuv).astype(np.int64) >> _SHIFT
    return (q << _SHIFT) + ((1 << _SHIFT) - 1) / 2


class ColourClassifier:
    """Classifies I420 pixels into up to 8 colours and locates each colour's centre of gravity.

    Args:
        models: one fitted :class:`~robotctl.vision.colour.ColourModel` per colour; bit ``i`` of
            the class image is ``models[i]``.
        threshold: a pixel belongs to a colour when its Mahalanobis distance is below this (> 0).
        min_pixels: fewest chroma pixels (each a 2x2 block of the full image) a colour needs
            before :meth:`centroids` reports a position for it (>= 1).

    Attributes:
        names: colour names, bit ``i`` of a class image is ``names[i]``.
        models, threshold, min_pixels: as given.
        lut: the ``(2**18,)`` uint8 table of class bits, indexed by
            ``(Y >> 2) << 12 | (U >> 2) << 6 | V >> 2``.

    Raises:
        CalibrationError: no or more than 8 colours, repeated names, bad threshold or min_pixels.
    """

    def __init__(self, models: Sequence[ColourModel], threshold: float = 3.0, *,
                 min_pixels: int = 10) -> None:
        names = tuple(m.name for m in models)
        if not 1 <= len(names) <= MAX_COLOURS:
            raise CalibrationError(
                f"a classifier takes 1 to {MAX_COLOURS} colours, got {len(names)}"
            )
        if len(set(names)) != len(names) or not all(isinstance(n, str) and n for n in names):
            raise CalibrationError(f"colour names must be unique non-empty strings, got {names}")
        if not (np.isfinite(threshold) and threshold > 0):
            raise CalibrationError(f"threshold must be a positive number, got {threshold!r}")
        if int(min_pixels) != min_pixels or min_pixels < 1:
            raise CalibrationError(f"min_pixels must be an integer >= 1, got {min_pixels!r}")
        self.models = tuple(models)
        self.names = names
        self.threshold = float(threshold)
        self.min_pixels = int(min_pixels)
        q = np.arange(_CELLS, dtype=np.uint32)
        grid = np.stack(np.meshgrid(q, q, q, indexing="ij"), axis=-1).reshape(-1, 3)
        self.lut = self.classify_exact(cell_representatives(grid << _SHIFT))
        bit_values = np.arange(256)
        self._members = np.stack(
            [(bit_values >> i) & 1 for i in range(len(names))]
        ).astype(np.float64)

    @classmethod
    def fit(cls, samples: Mapping[str, np.ndarray], threshold: float = 3.0, *,
            min_pixels: int = 10, min_std: Sequence[float] = DEFAULT_MIN_STD) -> ColourClassifier:
        """Fit one model per colour to ``samples``: name -> ``(N, 3)`` uint8 camera Y, U, V.

        ``min_std`` floors each model's residual standard deviations (see ``ColourModel.fit``).

        Raises:
            CalibrationError: unusable samples (see ``ColourModel.fit``), no or > 8 colours.
        """
        if not 1 <= len(samples) <= MAX_COLOURS:
            raise CalibrationError(
                f"a classifier takes 1 to {MAX_COLOURS} colours, got {len(samples)}"
            )
        models = [ColourModel.fit(name, s, min_std) for name, s in samples.items()]
        return cls(models, threshold, min_pixels=min_pixels)

    # -- classification -------------------------------------------------------------------------
    def distances(self, yuv: np.ndarray) -> np.ndarray:
        """Mahalanobis distance ``(..., n_colours)`` of camera (Y, U, V) rows ``(..., 3)``."""
        hsv = yuv_to_hsv(yuv)
        return np.stack([m.distance(hsv) for m in self.models], axis=-1)

    def classify_exact(self, yuv: np.ndarray) -> np.ndarray:
        """Class bits (uint8) of camera (Y, U, V) rows ``(..., 3)`` by the direct rule, no table."""
        inside = self.distances(yuv) < self.threshold
        weights = (1 << np.arange(len(self.names))).astype(np.uint8)
        return (inside * weights).sum(axis=-1).astype(np.uint8)

    def classify(self, frame: np.ndarray | Frame) -> np.ndarray:
        """``(H/2, W/2)`` uint8 class bits of an I420 frame (``(H*3//2, W)`` array or Frame)."""
        y, u, v = chroma_pixels(frame)
        idx = (y >> _SHIFT).astype(np.uint32)
        idx <<= 2 * QUANT_BITS
        part = (u >> _SHIFT).astype(np.uint32)
        part <<= QUANT_BITS
        idx |= part
        idx |= v >> _SHIFT
        return np.take(self.lut, idx)

    def centroids(self, frame: np.ndarray | Frame) -> dict[str, tuple[float, float] | None]:
        """Centre of gravity (x, y), full-resolution pixels, of each colour; None if too few.

        A chroma pixel (i, j) covers full-resolution pixels 2i..2i+1, so it counts at 2j + 0.5,
        2i + 0.5: unbiased for block-mean (camera) chroma, biased by up to +0.5 px for
        top-left-sited chroma (see the module docstring). A colour with fewer than
        ``min_pixels`` chroma pixels gets None.
        """
        bits = self.classify(frame)
        flat = bits.reshape(-1)
        where = np.flatnonzero(flat != 0)
        values = flat[where]
        rows, cols = np.divmod(where, bits.shape[1])
        counts = self._members @ np.bincount(values, minlength=256)
        sum_x = self._members @ np.bincount(values, weights=cols, minlength=256)
        sum_y = self._members @ np.bincount(values, weights=rows, minlength=256)
        out: dict[str, tuple[float, float] | None] = {}
        for i, name in enumerate(self.names):
            n = counts[i]
            out[name] = (
                (float(2.0 * sum_x[i] / n + 0.5), float(2.0 * sum_y[i] / n + 0.5))
                if n >= self.min_pixels else None
            )
        return out

    # -- files ----------------------------------------------------------------------------------
    def save(self, path: Path) -> None:
        """Write the models (the table is rebuilt on load) atomically to ``path`` (.npz)."""
        save_npz(
            Path(path), KIND,
            {"means": np.array([m.mean for m in self.models]),
             "covs": np.array([m.cov for m in self.models])},
            {"names": list(self.names), "threshold": self.threshold,
             "min_pixels": self.min_pixels},
        )

    @classmethod
    def load(cls, path: Path) -> ColourClassifier:
        """Read a classifier written by :meth:`save`.

        Raises:
            CalibrationError: missing, corrupt, truncated or another kind of file (message names
                ``path``).
        """
        try:
            _, arrays, meta = load_npz(Path(path), KIND)
        except CheckpointError as e:
            raise CalibrationError(str(e)) from e
        try:
            names, means, covs = meta["names"], arrays["means"], arrays["covs"]
            k = len(names)
            if means.shape != (k, 3) or covs.shape != (k, 3, 3):
                raise ValueError(f"means {means.shape} and covs {covs.shape} for {k} colours")
            if not (np.isfinite(means).all() and np.isfinite(covs).all()):
                raise ValueError("non-finite model parameters")
            models = [
                ColourModel(str(name), tuple(float(x) for x in mean),
                            tuple(tuple(float(x) for x in row) for row in cov))
                for name, mean, cov in zip(names, means, covs, strict=True)
            ]
            return cls(models, float(meta["threshold"]), min_pixels=int(meta["min_pixels"]))
        except (KeyError, TypeError, ValueError, np.linalg.LinAlgError) as e:
            raise CalibrationError(f"{path}: not a usable colour classifier ({e})") from e

    def __repr__(self) -> str:
        return (f"<ColourClassifier {', '.join(self.names)} threshold={self.threshold} "
                f"min_pixels={self.min_pixels}>")
