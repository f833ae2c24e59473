"""Calibration samples: read sample images, take a colour's pixels inside a rectangle or a mask.

Samples are chroma-resolution pixels (see :func:`robotctl.vision.colour.chroma_pixels`): a chroma
pixel is taken when its whole 2x2 block of full-resolution pixels lies in the region, so edge
pixels mixed with the surroundings stay out.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from robotctl.errors import CalibrationError
from robotctl.vision.colour import chroma_pixels

#: File suffixes read as raw I420 bytes (they need the frame size); others go through OpenCV.
RAW_SUFFIXES = (".yuv", ".i420")


def read_frame(path: Path, size: tuple[int, int] | None = None) -> np.ndarray:
    """The I420 frame ``(H*3//2, W)`` uint8 of an image file.

    PNG, JPEG and the rest of what ``cv2.imread`` reads are converted with OpenCV's
    ``COLOR_BGR2YUV_I420``; ``.yuv``/``.i420`` files are raw I420 bytes of ``size`` (W, H).

    Raises:
        CalibrationError: missing or unreadable file, odd image size, raw file without ``size``
            or of the wrong length (the message names ``path``).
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
        return data.reshape(h * 3 // 2, w)
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise CalibrationError(f"{path}: not an image OpenCV can read")
    h, w = bgr.shape[:2]
    if w % 2 or h % 2:
        raise CalibrationError(f"{path}: I420 needs an even width and height, got {w}x{h}")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV_I420)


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
