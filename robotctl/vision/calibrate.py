"""Calibration samples: read sample images, take a colour's pixels inside a rectangle or a mask.

Samples are chroma-resolution pixels (see :func:`robotctl.vision.colour.chroma_pixels`): a chroma
pixel is taken when its whole 2x2 block of full-resolution pixels lies in the region, so edge
pixels mixed with the surroundings stay out.

Two checks catch samples no single colour model should be fitted to: :func:`read_frame` refuses a
raw frame whose rows do not line up (a wrong ``--size`` of the same byte count, e.g. 240x320 for
a 320x240 frame), and :func:`check_one_colour` refuses a colour whose samples form two clusters
(two colours given one name, or a region that covers two colours).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from robotctl.errors import CalibrationError
from robotctl.vision.colour import DEFAULT_MIN_STD, MIN_SAMPLES, chroma_pixels, yuv_to_hsv

#: File suffixes read as raw I420 bytes (they need the frame size); others go through OpenCV.
RAW_SUFFIXES = (".yuv", ".i420")

#: A raw frame's luma must correlate one row down at least this fraction of how it correlates one
#: pixel right. Camera images are about isotropic at one pixel (ratio ~1.0); bytes of a 320x240
#: frame read as 240x320 give ~0.0 one "row" down, which is 240 pixels along the true row.
ROW_COHERENCE = 0.5
#: ... checked only when the luma correlates this much one pixel right: a flat, noisy frame has no
#: structure to tell a layout by (and no colour to mix up either).
MIN_STRUCTURE = 0.3
#: Two clusters in a colour's samples are two colours when their means lie more than this many
#: spreads apart (see :func:`two_colour_split`: one colour gives up to ~3.5, two 7 and more).
SPLIT_LIMIT = 6.0
#: A cluster must hold this share of a colour's samples (and MIN_SAMPLES): stray pixels do not.
SPLIT_MIN_SHARE = 0.10
#: Smallest spread (saturation units) of a cluster: the model's saturation floor, so clusters
#: closer than ``SPLIT_LIMIT`` times it are never called two colours.
SPLIT_MIN_STD = DEFAULT_MIN_STD[1]


def read_frame(path: Path, size: tuple[int, int] | None = None) -> np.ndarray:
    """The I420 frame ``(H*3//2, W)`` uint8 of an image file.

    PNG, JPEG and the rest of what ``cv2.imread`` reads are converted with OpenCV's
    ``COLOR_BGR2YUV_I420``; ``.yuv``/``.i420`` files are raw I420 bytes of ``size`` (W, H).

    Raises:
        CalibrationError: missing or unreadable file, odd image size, raw file without ``size``,
            of the wrong length or whose rows do not line up at that size (see
            :data:`ROW_COHERENCE`; the message names ``path``).
    """
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"{path}: no such image file")
    if path.suffix.lower() in RAW_SUFFIXES:
        if size is None:
            raise CalibrationError(f"{path}: a raw I420 file needs the frame size (--size WxH)")
        w, h = size
        if w <= 0 or h <= 0 or w % 2 or h % 2:
            raise CalibrationError(f"{path}: I420 needs an even width and height, got {w}x{h}")
        data = np.fromfile(path, dtype=np.uint8)
        if data.size != w * h * 3 // 2:
            raise CalibrationError(
                f"{path}: {data.size} bytes, a {w}x{h} I420 frame has {w * h * 3 // 2}"
            )
        _check_rows_line_up(path, data, w, h)
        return data.reshape(h * 3 // 2, w)
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise CalibrationError(f"{path}: not an image OpenCV can read")
    h, w = bgr.shape[:2]
    if w % 2 or h % 2:
        raise CalibrationError(f"{path}: I420 needs an even width and height, got {w}x{h}")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV_I420)


def _correlation(x: np.ndarray, lag: int) -> float:
    """Correlation coefficient of the 1-D signal ``x`` with itself ``lag`` samples on."""
    a, b = x[:-lag] - x[:-lag].mean(), x[lag:] - x[lag:].mean()
    norm = float(np.sqrt((a @ a) * (b @ b)))
    return float(a @ b) / norm if norm > 0 else 0.0


def _check_rows_line_up(path: Path, data: np.ndarray, w: int, h: int) -> None:
    """Refuse raw bytes whose luma does not continue one row of ``w`` pixels down."""
    luma = data[: w * h].astype(np.float64)
    across, down = _correlation(luma, 1), _correlation(luma, w)
    if across < MIN_STRUCTURE or down >= ROW_COHERENCE * across:
        return
    hint = f"is --size {w}x{h} right?"
    if h != w and _correlation(luma, h) >= ROW_COHERENCE * across:
        hint += f" (the bytes line up as a {h}x{w} frame)"
    raise CalibrationError(
        f"{path}: read as {w}x{h}, the rows do not line up (luma correlation {down:.2f} one row "
        f"down, {across:.2f} one pixel right); {hint}"
    )


def _stack(frame: np.ndarray, take: np.ndarray) -> np.ndarray:
    y, u, v = chroma_pixels(frame)
    return np.stack([y[take], u[take], v[take]], axis=1)


def samples_in_rect(frame: np.ndarray, rect: tuple[int, int, int, int]) -> np.ndarray:
    """``(N, 3)`` uint8 (Y, U, V) chroma pixels whose 2x2 block lies inside ``rect``.

    ``rect`` is ``(x, y, width, height)`` in full-resolution pixels, origin top-left.

    Raises:
        CalibrationError: the rectangle is empty, leaves the image or holds no whole 2x2 block.
    """
    x, y, w, h = (int(c) for c in rect)
    height, width = frame.shape[0] * 2 // 3, frame.shape[1]
    if w <= 0 or h <= 0 or x < 0 or y < 0 or x + w > width or y + h > height:
        raise CalibrationError(
            f"rectangle x={x} y={y} w={w} h={h} is empty or leaves the {width}x{height} image"
        )
    i0, i1 = (y + 1) // 2, (y + h) // 2
    j0, j1 = (x + 1) // 2, (x + w) // 2
    if i1 <= i0 or j1 <= j0:
        raise CalibrationError(f"rectangle x={x} y={y} w={w} h={h} holds no whole 2x2 block")
    take = np.zeros((height // 2, width // 2), dtype=bool)
    take[i0:i1, j0:j1] = True
    return _stack(frame, take)


def samples_in_mask(frame: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``(N, 3)`` uint8 (Y, U, V) chroma pixels whose 2x2 block is all non-zero in ``mask``.

    Raises:
        CalibrationError: ``mask`` is not ``(H, W)`` like the frame, or selects no whole block.
    """
    height, width = frame.shape[0] * 2 // 3, frame.shape[1]
    mask = np.asarray(mask)
    if mask.shape != (height, width):
        raise CalibrationError(f"mask is {mask.shape}, the image is ({height}, {width})")
    inside = mask != 0
    take = inside[0::2, 0::2] & inside[0::2, 1::2] & inside[1::2, 0::2] & inside[1::2, 1::2]
    if not take.any():
        raise CalibrationError("mask selects no whole 2x2 block of pixels")
    return _stack(frame, take)


def read_mask(path: Path) -> np.ndarray:
    """A mask image as a 2-D uint8 array (non-zero: the colour); any image OpenCV reads.

    Raises:
        CalibrationError: missing or unreadable file (the message names ``path``).
    """
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"{path}: no such mask file")
    mask = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if mask is None:
        raise CalibrationError(f"{path}: not an image OpenCV can read")
    return mask


def chroma_vectors(yuv: np.ndarray) -> np.ndarray:
    """``(N, 2)`` chroma ``s (cos h, sin h)`` of camera (Y, U, V) rows: hue and saturation as one
    point, so hue wraps and the hue of greys (s ~ 0) does not matter; a gain leaves it unchanged."""
    hsv = yuv_to_hsv(yuv)
    return hsv[:, 1:2] * np.stack([np.cos(hsv[:, 0]), np.sin(hsv[:, 0])], axis=1)


def _bisect(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Otsu split of the 1-D values ``p``: (indices below, indices above, separation)."""
    order = np.argsort(p, kind="stable")
    x = p[order]
    n = len(x)
    k = np.arange(1, n)
    total = np.cumsum(x)
    m1, m2 = total[:-1] / k, (total[-1] - total[:-1]) / (n - k)
    cut = int(np.argmax(k * (n - k) * (m1 - m2) ** 2)) + 1
    lo, hi = x[:cut], x[cut:]
    within2 = (lo.var() * len(lo) + hi.var() * len(hi)) / n
    return order[:cut], order[cut:], float((hi.mean() - lo.mean()) / np.sqrt(
        within2 + SPLIT_MIN_STD**2))


def two_colour_split(yuv: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """The two most separate clusters in colour samples, and how far apart they are.

    The chroma vectors (:func:`chroma_vectors`) are projected on their principal axis and split
    where the between-cluster variance is largest (Otsu); each part is split again the same way
    once, so three or four colours (two patches and the ceiling between them) are found too. A
    split's separation is the distance of its cluster means over ``sqrt(within**2 +
    SPLIT_MIN_STD**2)``, ``within`` the clusters' pooled standard deviation along the axis.
    Only splits whose clusters both hold ``MIN_SAMPLES`` samples and ``SPLIT_MIN_SHARE`` of all
    count. Splitting one Gaussian gives 2.65 and a uniform spread 3.46 whatever their width (at
    most 5.3 in 24,000 draws of 40 to 2,000 samples, floor left out); the simulator's colours
    give at most 3.0 (gain 0.4 and noise 6 included), any two of them 10 to 24, a square a
    quarter off its patch 7 to 8.

    Returns:
        ``(first, second, separation)``: boolean masks of the two clusters (samples of further
        clusters are in neither) and their separation; empty masks and 0.0 without a split.
    """
    n = len(yuv)
    least = max(MIN_SAMPLES, SPLIT_MIN_SHARE * n)
    first, second, best = np.zeros(n, bool), np.zeros(n, bool), 0.0
    z = chroma_vectors(yuv) if n else np.zeros((0, 2))
    todo = [(np.arange(n), 0)]
    while todo:
        idx, depth = todo.pop()
        if depth > 1 or len(idx) < 2 * least:
            continue
        part = z[idx] - z[idx].mean(axis=0)
        _, vectors = np.linalg.eigh(part.T @ part)
        lo, hi, separation = _bisect(part @ vectors[:, -1])
        if min(len(lo), len(hi)) >= least and separation > best:
            first[:], second[:], best = False, False, separation
            first[idx[lo]], second[idx[hi]] = True, True
        todo += [(idx[lo], depth + 1), (idx[hi], depth + 1)]
    return first, second, best


def check_one_colour(name: str, regions: Sequence[tuple[str, np.ndarray]]) -> None:
    """Refuse the samples of colour ``name`` when they hold two colours.

    ``regions`` are ``(label, (N, 3) camera Y, U, V samples)``, one per region the colour was
    sampled in; the labels name the regions in the message. Two colours: the clusters of
    :func:`two_colour_split` lie more than :data:`SPLIT_LIMIT` apart. Lighting does not split a
    colour: a gain changes value, not hue or saturation.

    Raises:
        CalibrationError: two colours; the message names ``name``, both clusters and the
            regions they come from.
    """
    yuv = np.concatenate([np.asarray(s).reshape(-1, 3) for _, s in regions])
    first, second, separation = two_colour_split(yuv)
    if separation <= SPLIT_LIMIT:
        return
    z = chroma_vectors(yuv)

    def describe(take: np.ndarray) -> str:
        x, y = z[take].mean(axis=0)
        sat, share = float(np.hypot(x, y)), f"({take.mean():.0%})"
        if sat < 0.1:  # hue means nothing for a grey
            return f"grey s {sat:.2f} {share}"
        return f"hue {round(float(np.degrees(np.arctan2(y, x)))) % 360} deg s {sat:.2f} {share}"

    ends = np.cumsum([len(s) for _, s in regions])[:-1]
    counts = [(int(a.sum()), int(b.sum())) for a, b in zip(np.split(first, ends),
                                                           np.split(second, ends), strict=True)]
    both = [min(a, b) / (a + b) if a + b else 0.0 for a, b in counts]
    mixed = int(np.argmax(both))
    if both[mixed] >= SPLIT_MIN_SHARE:
        where = f"{regions[mixed][0]} covers both"
    else:
        one = int(np.argmax([a for a, _ in counts]))
        two = int(np.argmax([b for _, b in counts]))
        where = f"{regions[one][0]} is the first, {regions[two][0]} the second"
    raise CalibrationError(
        f"colour {name!r}: the samples hold two colours, {describe(first)} and "
        f"{describe(second)}, {separation:.1f} spreads apart ({where}); sample one colour per "
        "name, each region inside one patch"
    )
