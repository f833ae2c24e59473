"""Where ColourClassifier.centroids puts a colour, for the two ways I420 chroma is sited.

A sharp-edged rectangle at a known sub-pixel position, its full-resolution RGB from exact pixel
area coverage, turned into I420 two ways: U and V the mean of each 2x2 block (what a camera's ISP
produces, and ``sim_backend.camera``) and OpenCV's ``COLOR_BGR2YUV_I420`` (the top-left pixel of
each block). Pixel u's centre is at u (``robotctl.tasks.centre`` normalises ``(x + 0.5) / W``).
Over every sub-pixel phase the centroid of a block-sited frame is unbiased; an OpenCV frame's lies
right and down by up to half a pixel, less the more the colour's luma differs from its surround
(the classifier pairs top-left chroma with the block's mean luma), as the module docstring of
``robotctl.vision.lut`` says.
"""

import cv2
import numpy as np
import pytest

from robotctl.vision import ColourClassifier
from robotctl.vision.colour import RGB_TO_YUV, YUV_OFFSET, chroma_pixels

W, H = 64, 48
RED = (170.0, 40.0, 40.0)     # much darker than the background
PALE = (255.0, 170.0, 170.0)  # about the background's luma
BG = np.array([200.0, 200.0, 195.0])  # the background (RGB)
PHASES = np.arange(16) / 8            # sub-pixel offsets 0, 1/8 .. 15/8: every phase of a block


def coverage(lo: float, hi: float, n: int) -> np.ndarray:
    """Share of each pixel (centre at its index, one wide) inside [lo, hi]."""
    centres = np.arange(n, dtype=np.float64)
    return np.clip(np.minimum(centres + 0.5, hi) - np.maximum(centres - 0.5, lo), 0.0, 1.0)


def rectangle_rgb(fg: tuple[float, float, float], x0: float, x1: float, y0: float, y1: float
                  ) -> np.ndarray:
    """(H, W, 3) uint8 RGB of an ``fg`` rectangle [x0, x1] x [y0, y1] (pixel coordinates) on BG."""
    cover = coverage(y0, y1, H)[:, None] * coverage(x0, x1, W)[None, :]
    return np.rint(BG + cover[..., None] * (np.asarray(fg) - BG)).astype(np.uint8)


def i420(rgb: np.ndarray, siting: str) -> np.ndarray:
    """I420 of ``rgb``: chroma the 2x2 ``"mean"`` (camera) or OpenCV's own (``"opencv"``)."""
    if siting == "opencv":
        return cv2.cvtColor(np.ascontiguousarray(rgb[..., ::-1]), cv2.COLOR_BGR2YUV_I420)
    yuv = rgb.astype(np.float64) @ RGB_TO_YUV.T + YUV_OFFSET
    uv = yuv[..., 1:].reshape(H // 2, 2, W // 2, 2, 2).mean(axis=(1, 3))
    planes = [np.rint(yuv[..., 0]), np.rint(uv[..., 0]).reshape(-1, W),
              np.rint(uv[..., 1]).reshape(-1, W)]
    return np.clip(np.concatenate(planes), 0, 255).astype(np.uint8)


def errors(fg: tuple[float, float, float], siting: str) -> np.ndarray:
    """(phases, 2) signed centroid errors (found - true), pixels, of 13.3 x 9.7 ``fg``
    rectangles, the classifier calibrated on a noisy block-sited frame of the colour."""
    y, u, v = chroma_pixels(i420(rectangle_rgb(fg, 10, 50, 10, 40), "mean"))
    inside = np.stack([y[8:18, 8:22], u[8:18, 8:22], v[8:18, 8:22]], axis=-1).reshape(-1, 3)
    noise = np.random.default_rng(0).integers(-2, 3, inside.shape)
    clf = ColourClassifier.fit({"c": np.clip(inside + noise, 0, 255).astype(np.uint8)},
                               min_pixels=1)
    out = []
    for p in PHASES:
        x0, y0 = 20.0 + p, 15.0 + (p * 5) % 2  # x and y meet different phases together
        x1, y1 = x0 + 13.3, y0 + 9.7
        found = clf.centroids(i420(rectangle_rgb(fg, x0, x1, y0, y1), siting))["c"]
        out.append((found[0] - (x0 + x1) / 2, found[1] - (y0 + y1) / 2))
    return np.array(out)


def test_opencv_bgr2yuv_i420_takes_the_top_left_pixel_of_each_block():
    rgb = np.random.default_rng(1).integers(0, 256, (H, W, 3), dtype=np.uint8)
    frame = i420(rgb, "opencv")
    u = frame[H : H + H // 4].reshape(H // 2, W // 2)
    per_pixel_u = rgb.astype(np.float64) @ RGB_TO_YUV[1] + YUV_OFFSET[1]
    assert np.abs(u - per_pixel_u[0::2, 0::2]).max() <= 0.51
    block_mean = per_pixel_u.reshape(H // 2, 2, W // 2, 2).mean(axis=(1, 3))
    assert np.abs(u - block_mean).max() > 10


@pytest.mark.parametrize("fg", [RED, PALE], ids=["red", "pale"])
def test_centroids_are_unbiased_for_block_mean_chroma(fg):
    err = errors(fg, "mean")
    # a chroma pixel (i, j) counted at (2j + 0.5, 2i + 0.5); at 2j, 2i this would be -0.5
    assert np.abs(err.mean(axis=0)).max() < 0.1, err.mean(axis=0)
    assert np.abs(err).max() <= 1.0, err  # one chroma pixel more or less at an edge


def test_centroids_of_opencv_sited_chroma_lie_right_and_down_by_up_to_half_a_pixel():
    red, pale = errors(RED, "opencv").mean(axis=0), errors(PALE, "opencv").mean(axis=0)
    # the same luma as the surround: the top-left chroma decides alone, +0.5 px
    assert np.allclose(pale, 0.5, atol=0.1), pale
    # a dark colour: the block's mean luma rejects edge blocks too, so less (about +0.25 px)
    assert ((red > 0.1) & (red < 0.4)).all(), red
