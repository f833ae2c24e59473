"""Colour landmarks on QVGA I420 frames: robotctl's LUT beside OpenCV's usual pipeline.

On the same rendered frames (5 colour patches, lighting the calibration never saw), times
``ColourClassifier.classify + centroids`` and OpenCV's cvtColor I420 -> BGR -> HSV, one inRange
per colour (two, OR-ed, for a hue interval that wraps round 0) with bounds from the same
calibration (mean +- threshold standard deviations per HSV channel) and moments; prints the median
and p90 microseconds per frame, the speed-up, and each pipeline's centroid error against the true
patch centres. Also times the renderer itself. Frames are rendered first; then each pipeline runs
over all of them in turn (``--passes`` times, alternating), each call timed on its own.

Run: ``cd /work/main && .venv/bin/python -m bench.vision [--frames 300] [--seed 0]``
"""

from __future__ import annotations

import argparse
import math
import time

import cv2
import numpy as np

from robotctl.vision import ColourClassifier
from sim_backend.camera import CeilingRenderer, Lighting
from sim_backend.scenarios import SCENARIOS

SCENE = SCENARIOS["colours"]
PATCHES = SCENE.patches


def calibrate(renderer: CeilingRenderer, rng: np.random.Generator) -> ColourClassifier:
    """Gains 0.9..1.1 and gradients up to 0.1 at six poses (as tests/test_colour_classifier.py)."""
    parts: dict[str, list[np.ndarray]] = {}
    for pose in renderer.poses_in_view(6, rng, around=(2.0, 2.0)):
        for gain in (0.9, 1.0, 1.1):
            for gradient in ((0.0, 0.0), (0.1, -0.1), (-0.1, 0.1)):
                for name, s in renderer.sample_patches(pose, Lighting(gain, gradient)).items():
                    parts.setdefault(name, []).append(s)
    return ColourClassifier.fit({n: np.concatenate(p) for n, p in parts.items()})


def opencv_ranges(clf: ColourClassifier) -> list[list[tuple[np.ndarray, np.ndarray]]]:
    """Per colour, the inRange (low, high) boxes in OpenCV HSV units (H 0..180, S and V 0..255)."""
    k = clf.threshold
    boxes = []
    for m in clf.models:
        std = np.sqrt(np.diag(np.asarray(m.cov)))
        h = math.degrees(m.mean[0]) / 2
        dh = math.degrees(std[0]) / 2 * k
        s_lo, s_hi = (np.clip([m.mean[1] - k * std[1], m.mean[1] + k * std[1]], 0, 1) * 255)
        v_lo, v_hi = (np.clip([m.mean[2] - k * std[2], m.mean[2] + k * std[2]], 0, 1) * 255)
        lo, hi = h - dh, h + dh
        spans = [(lo, hi)] if lo >= 0 and hi <= 180 else (
            [(0, hi - 180), (lo, 180)] if hi > 180 else [(0, hi), (lo + 180, 180)]
        )
        boxes.append([(np.array([a, s_lo, v_lo]), np.array([b, s_hi, v_hi])) for a, b in spans])
    return boxes


def opencv_centroids(frame: np.ndarray, names: tuple[str, ...], boxes: list) -> dict:
    bgr = cv2.cvtColor(frame, cv2.COLOR_YUV2BGR_I420)
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    out = {}
    for name, spans in zip(names, boxes, strict=True):
        mask = cv2.inRange(hsv, *spans[0])
        for lo, hi in spans[1:]:
            mask = cv2.bitwise_or(mask, cv2.inRange(hsv, lo, hi))
        m = cv2.moments(mask, binaryImage=True)
        out[name] = (m["m10"] / m["m00"], m["m01"] / m["m00"]) if m["m00"] > 0 else None
    return out


def errors(found: dict, truth: dict) -> list[float]:
    return [math.hypot(found[n][0] - u, found[n][1] - v) if found[n] is not None else math.inf
            for n, (u, v) in truth.items()]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--passes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    renderer = CeilingRenderer(SCENE.camera, PATCHES, seed=args.seed)
    clf = calibrate(renderer, rng)
    boxes = opencv_ranges(clf)
    lights = [Lighting(g, gr) for g in (0.75, 1.0, 1.25) for gr in ((0.3, 0.2), (-0.3, 0.2))]
    poses = renderer.poses_in_view(args.frames, rng, around=(2.0, 2.0))

    frames, render_us = [], []
    for i, pose in enumerate(poses):
        t0 = time.perf_counter_ns()
        frames.append(renderer.render(pose, lights[i % len(lights)]))
        render_us.append((time.perf_counter_ns() - t0) / 1e3)
    truths = [renderer.true_centres(pose) for pose in poses]

    def ours(frame: np.ndarray) -> dict:
        return clf.centroids(frame)

    def theirs(frame: np.ndarray) -> dict:
        return opencv_centroids(frame, clf.names, boxes)

    # passes over all frames, alternating pipelines; each frame is timed once per pass
    lut_us, cv_us, lut_err, cv_err = [], [], [], []
    for _ in range(args.passes):
        for run, times, errs in ((ours, lut_us, lut_err), (theirs, cv_us, cv_err)):
            for frame, truth in zip(frames, truths, strict=True):
                t0 = time.perf_counter_ns()
                found = run(frame)
                times.append((time.perf_counter_ns() - t0) / 1e3)
                errs += errors(found, truth)

    def row(label: str, us: list[float], err: list[float]) -> str:
        e = np.array(err)
        found = np.isfinite(e)
        return (f"{label:<44} {np.median(us):9.0f} {np.percentile(us, 90):8.0f} "
                f"{e[found].mean():9.3f} {e[found].max():8.3f} {found.mean() * 100:7.1f}%")

    print(f"{len(poses)} QVGA I420 frames x {args.passes} passes, {len(PATCHES)} colours, "
          "gains 0.75/1.0/1.25 with +-15% gradients (calibrated at 0.9..1.1); per frame:")
    print(f"{'pipeline':<44} {'median us':>9} {'p90 us':>8} {'err mean':>9} {'err max':>8} "
          f"{'found':>8}")
    print(row("robotctl ColourClassifier.centroids (LUT)", lut_us, lut_err))
    n_ranges = sum(len(b) for b in boxes)
    print(row(f"OpenCV I420>BGR>HSV, {n_ranges} inRange, moments", cv_us, cv_err))
    print(f"speed-up: {np.median(cv_us) / np.median(lut_us):.1f}x (median), "
          f"{np.percentile(cv_us, 90) / np.percentile(lut_us, 90):.1f}x (p90)")
    print(f"renderer CeilingRenderer.render: median {np.median(render_us) / 1e3:.3f} ms, "
          f"p90 {np.percentile(render_us, 90) / 1e3:.3f} ms per frame")


if __name__ == "__main__":
    main()
