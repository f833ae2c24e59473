"""Colour landmarks on I420 frames: robotctl's LUT beside OpenCV's usual pipeline.

On the same frames (8 coloured discs on a ceiling, seen at random poses under lighting the
calibration never saw), for 1 to 8 colours and QVGA (320x240) and VGA (640x480) frames, times

- a ``frame.copy()`` (the floor: what touching every byte of the frame once costs),
- robotctl's ``ColourClassifier.centroids`` (the LUT at chroma resolution, three ``bincount``),
- OpenCV's cvtColor I420 -> BGR -> HSV, one ``inRange`` per colour (two, OR-ed, for a hue
  interval that wraps round 0) with bounds from the same calibration (mean +- threshold standard
  deviations per HSV channel) and ``moments``,

and prints the median and p90 microseconds per frame, the speed-up and each pipeline's centroid
error against the true disc centres (pixel u's centre at u) for both chroma sitings:

- ``camera``: each U/V sample the mean of its 2x2 block, as camera ISPs produce (and as
  ``sim_backend.camera`` renders),
- ``top-left``: OpenCV's ``cvtColor(bgr, COLOR_BGR2YUV_I420)``, which keeps the top-left pixel of
  each block.

The bench renders its own scene (full-resolution RGB with anti-aliased disc edges, lighting, sensor
noise, then rounded to 8 bits) and makes both sitings from the same RGB frame, with the same luma;
times are measured on the camera-sited frames (neither pipeline's cost depends on the siting).
The classifier is calibrated once, on camera-sited QVGA frames at gains 0.9..1.1, and used for
both sizes; colour count k uses the first k colours of the scene. Each pipeline runs over all
frames in turn (``--passes`` times, alternating), each call timed on its own.

Examples (from the repository root)::

    .venv/bin/python -m bench.vision --quick     # 30 frames, 1 pass: about a minute
    .venv/bin/python -m bench.vision             # the documented run: 300 frames x 3 passes
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass

import cv2
import numpy as np

from bench.machine import describe, load
from robotctl.vision import ColourClassifier
from robotctl.vision.colour import RGB_TO_YUV, YUV_OFFSET
from sim_backend.camera import CeilingPatch, PinholeCamera

#: (name, RGB): the first five are the "colours" scenario's; hues 0, 131, 231, 55, 305, 28, 185,
#: 272 degrees, all of saturation about 0.75.
COLOURS = (
    ("red", (170, 40, 40)), ("green", (40, 150, 60)), ("blue", (40, 60, 170)),
    ("yellow", (170, 160, 40)), ("magenta", (160, 40, 150)), ("orange", (180, 100, 30)),
    ("cyan", (40, 150, 160)), ("purple", (110, 40, 170)),
)
CENTRE_M = (2.0, 2.0)
RING_M, RADIUS_M = 0.3, 0.09  # discs on a ring around CENTRE_M, 45 degrees apart
PATCHES = tuple(
    CeilingPatch(name, (CENTRE_M[0] + RING_M * math.cos(k * math.pi / 4),
                        CENTRE_M[1] + RING_M * math.sin(k * math.pi / 4)), RADIUS_M, rgb)
    for k, (name, rgb) in enumerate(COLOURS)
)
BACKGROUND_RGB = (200.0, 200.0, 195.0)
SIZES = {"QVGA": (320, 240), "VGA": (640, 480)}
SITINGS = ("camera", "top-left")
NOISE_STD = 2.0  # sensor noise, RGB grey levels, before the chroma is sited


@dataclass(frozen=True)
class Light:
    """Gain and gradient (x, y) of one frame's illumination (as ``sim_backend.camera.Lighting``)."""

    gain: float
    gradient: tuple[float, float] = (0.0, 0.0)


class Scene:
    """Renders the ring of discs seen by ``camera`` as 8-bit RGB and sites its chroma both ways."""

    def __init__(self, camera: PinholeCamera, seed: int) -> None:
        self.camera = camera
        w, h = camera.width, camera.height
        self._u = np.arange(w, dtype=np.float32)
        self._v = np.arange(h, dtype=np.float32)
        rng = np.random.default_rng(seed)
        self._noise = (rng.standard_normal(2 * w * h * 3) * NOISE_STD).astype(np.float32)
        self._rng = rng

    def semi_axes(self, patch: CeilingPatch) -> tuple[float, float]:
        cam = self.camera
        return (patch.radius_m * cam.fx / cam.ceiling_height_m,
                patch.radius_m * cam.fy / cam.ceiling_height_m)

    def true_centres(self, pose: tuple[float, float, float]) -> dict[str, tuple[float, float]]:
        return {p.name: self.camera.project(pose, p.centre_m) for p in PATCHES}

    def poses(self, n: int, rng: np.random.Generator, margin_px: float = 3.0
              ) -> list[tuple[float, float, float]]:
        """``n`` random poses near the ring's centre from which every disc is wholly in view."""
        cam, out = self.camera, []
        while len(out) < n:
            pose = (CENTRE_M[0] + rng.uniform(-0.2, 0.2), CENTRE_M[1] + rng.uniform(-0.2, 0.2),
                    rng.uniform(-math.pi, math.pi))
            ok = True
            for p in PATCHES:
                (u, v), (a, b) = cam.project(pose, p.centre_m), self.semi_axes(p)
                if not (a + margin_px < u < cam.width - 1 - a - margin_px
                        and b + margin_px < v < cam.height - 1 - b - margin_px):
                    ok = False
                    break
            if ok:
                out.append(pose)
        return out

    def rgb(self, pose: tuple[float, float, float], light: Light, noise: bool = True
            ) -> np.ndarray:
        """``(H, W, 3)`` uint8 RGB: discs with a one-pixel linear edge ramp, lit, noisy."""
        cam = self.camera
        img = np.empty((cam.height, cam.width, 3), np.float32)
        img[:] = BACKGROUND_RGB
        for p in PATCHES:
            uc, vc = cam.project(pose, p.centre_m)
            a, b = self.semi_axes(p)
            u0, u1 = max(0, math.floor(uc - a) - 2), min(cam.width, math.ceil(uc + a) + 3)
            v0, v1 = max(0, math.floor(vc - b) - 2), min(cam.height, math.ceil(vc + b) + 3)
            cover = coverage(self._u[u0:u1] - uc, self._v[v0:v1] - vc, a, b)
            box = img[v0:v1, u0:u1]
            box += cover[..., None] * (np.asarray(p.rgb, np.float32) - box)
        gx, gy = light.gradient
        illum = light.gain * (1.0 + gy * (self._v[:, None] - cam.cy) / (cam.height - 1)
                              + gx * (self._u[None, :] - cam.cx) / (cam.width - 1))
        img *= illum[..., None]
        if noise:
            start = int(self._rng.integers(0, len(self._noise) - img.size + 1))
            img += self._noise[start : start + img.size].reshape(img.shape)
        return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def coverage(du: np.ndarray, dv: np.ndarray, a: float, b: float) -> np.ndarray:
    """Share (0..1) of each pixel inside the ellipse ``(du/a)^2 + (dv/b)^2 <= 1``: a linear ramp
    over the pixel's signed distance to the edge (-0.5..0.5 px), symmetric about the edge."""
    x, y = du[None, :] / a, dv[:, None] / b
    r = np.sqrt(x * x + y * y)
    grad = np.sqrt((x / a) ** 2 + (y / b) ** 2) / np.maximum(r, 1e-9)
    return np.clip(0.5 - (r - 1.0) / np.maximum(grad, 1e-9), 0.0, 1.0)


def i420(rgb: np.ndarray, siting: str) -> np.ndarray:
    """I420 of 8-bit ``rgb``: ``"top-left"`` is OpenCV's BGR2YUV_I420; ``"camera"`` has the same
    luma and each U/V the rounded mean of its 2x2 block (BT.601 studio swing, OpenCV's
    coefficients)."""
    frame = cv2.cvtColor(np.ascontiguousarray(rgb[..., ::-1]), cv2.COLOR_BGR2YUV_I420)
    if siting == "top-left":
        return frame
    h, w = rgb.shape[:2]
    block = rgb.reshape(h // 2, 2, w // 2, 2, 3).astype(np.float32).mean(axis=(1, 3))
    uv = np.clip(np.rint(block @ RGB_TO_YUV[1:].T.astype(np.float32) + YUV_OFFSET[1:]), 0, 255)
    frame[h:] = np.concatenate([uv[..., 0].reshape(-1, w), uv[..., 1].reshape(-1, w)])
    return frame


def calibration_samples(scene: Scene, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Chroma pixels (2x2 mean Y, U, V) whose block lies 1.5 px inside each disc: six poses,
    gains 0.9..1.1 and gradients up to 0.1, camera siting (as tests/test_colour_classifier.py)."""
    cam = scene.camera
    w, h = cam.width, cam.height
    bu = np.arange(0, w, 2) + 0.5
    bv = np.arange(0, h, 2) + 0.5
    parts: dict[str, list[np.ndarray]] = {}
    for pose in scene.poses(6, rng):
        for gain in (0.9, 1.0, 1.1):
            for gradient in ((0.0, 0.0), (0.1, -0.1), (-0.1, 0.1)):
                frame = i420(scene.rgb(pose, Light(gain, gradient)), "camera").astype(np.uint16)
                y = frame[:h]
                y = (y[0::2, 0::2] + y[0::2, 1::2] + y[1::2, 0::2] + y[1::2, 1::2] + 2) >> 2
                u = frame[h : h + h // 4].reshape(h // 2, w // 2)
                v = frame[h + h // 4 :].reshape(h // 2, w // 2)
                for p in PATCHES:
                    uc, vc = cam.project(pose, p.centre_m)
                    a, b = scene.semi_axes(p)
                    du, dv = np.abs(bu - uc) + 2.5, np.abs(bv - vc) + 2.5
                    inside = (dv[:, None] / b) ** 2 + (du[None, :] / a) ** 2 <= 1.0
                    parts.setdefault(p.name, []).append(
                        np.stack([y[inside], u[inside], v[inside]], axis=1).astype(np.uint8))
    return {n: np.concatenate(p) for n, p in parts.items()}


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


@dataclass
class Times:
    """Per-call wall and process CPU times (all threads, so OpenCV's workers count), us."""

    wall: list[float]
    cpu: list[float]

    def __init__(self) -> None:
        self.wall, self.cpu = [], []


def timed(fn, frames: list[np.ndarray], out: Times) -> None:
    for frame in frames:
        c0, t0 = time.process_time_ns(), time.perf_counter_ns()
        fn(frame)
        t1, c1 = time.perf_counter_ns(), time.process_time_ns()
        out.wall.append((t1 - t0) / 1e3)
        out.cpu.append((c1 - c0) / 1e3)


def offsets(fn, frames: list[np.ndarray], truths: list[dict], names: tuple[str, ...]
            ) -> np.ndarray:
    """(n, 2) signed (found - true) offsets, pixels; NaN rows for colours not found."""
    rows = []
    for frame, truth in zip(frames, truths, strict=True):
        found = fn(frame)
        for n in names:
            f, (u, v) = found[n], truth[n]
            rows.append((math.nan, math.nan) if f is None else (f[0] - u, f[1] - v))
    return np.array(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=300, help="frames per size (300)")
    parser.add_argument("--passes", type=int, default=3, help="timed passes over them (3)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--opencv-threads", type=int, default=None,
                        help="cv2.setNumThreads (default: OpenCV's own choice)")
    parser.add_argument("--quick", action="store_true", help="30 frames, 1 pass")
    args = parser.parse_args(argv)
    if args.quick:
        args.frames, args.passes = 30, 1
    if args.opencv_threads is not None:
        cv2.setNumThreads(args.opencv_threads)
    print(describe(f"numpy {np.__version__}",
                   f"OpenCV {cv2.__version__} ({cv2.getNumThreads()} threads)"))
    rng = np.random.default_rng(args.seed)
    qvga = Scene(PinholeCamera(*SIZES["QVGA"]), args.seed)
    samples = calibration_samples(qvga, rng)
    names = tuple(n for n, _ in COLOURS)
    classifiers = [ColourClassifier.fit({n: samples[n] for n in names[:k]})
                   for k in range(1, len(names) + 1)]
    poses = qvga.poses(args.frames, rng)
    lights = [Light(g, gr) for g in (0.75, 1.0, 1.25) for gr in ((0.3, 0.2), (-0.3, 0.2))]
    print(f"{args.frames} frames per size x {args.passes} passes; 8 discs in every frame, the "
          "first k colours searched; gains 0.75/1.0/1.25 with +-15% gradients (calibrated at "
          "0.9..1.1 on camera-sited QVGA); us per frame, centroid error in full-resolution px")
    print("times: wall median, wall p90, CPU median; speed-up = OpenCV / LUT, wall and CPU "
          "medians; err: mean/max centroid distance, camera and top-left siting")
    head = (f"{'size':<5} {'k':>2} | {'copy':>4} | {'LUT':>5} {'p90':>5} {'cpu':>5} | "
            f"{'OpenCV':>6} {'p90':>6} {'cpu':>6} | {'speed-up':>10} | {'LUT err cam':>11} "
            f"{'top-left':>9} | {'CV err cam':>10} {'top-left':>9} | {'found':>9}")
    bias_lines = []
    print(head)
    print("-" * len(head))
    for size, (w, h) in SIZES.items():
        scene = qvga if size == "QVGA" else Scene(PinholeCamera(w, h), args.seed)
        rgbs = [scene.rgb(pose, lights[i % len(lights)]) for i, pose in enumerate(poses)]
        frames = {s: [i420(rgb, s) for rgb in rgbs] for s in SITINGS}
        truths = [scene.true_centres(pose) for pose in poses]
        del rgbs
        copy_us = Times()
        for _ in range(args.passes):
            timed(np.ndarray.copy, frames["camera"], copy_us)
        bias = {}
        for k, clf in enumerate(classifiers, start=1):
            boxes = opencv_ranges(clf)

            def ours(frame, clf=clf):
                return clf.centroids(frame)

            def theirs(frame, clf=clf, boxes=boxes):
                return opencv_centroids(frame, clf.names, boxes)

            lut_us, cv_us = Times(), Times()
            for _ in range(args.passes):
                timed(ours, frames["camera"], lut_us)
                timed(theirs, frames["camera"], cv_us)
            err = {(p, s): offsets(fn, frames[s], truths, clf.names)
                   for p, fn in (("lut", ours), ("cv", theirs)) for s in SITINGS}
            bias[k] = {key: np.nanmean(e, axis=0) for key, e in err.items()}
            dist = {key: np.hypot(e[:, 0], e[:, 1]) for key, e in err.items()}
            found = {p: np.isfinite(dist[(p, "camera")]).mean() for p in ("lut", "cv")}

            def mean_max(d: np.ndarray) -> str:
                d = d[np.isfinite(d)]
                return f"{d.mean():.3f}/{d.max():.2f}" if len(d) else "-"

            lm, cm = np.median(lut_us.wall), np.median(cv_us.wall)
            lc, cc = np.median(lut_us.cpu), np.median(cv_us.cpu)
            print(f"{size:<5} {k:>2} | {np.median(copy_us.wall):4.0f} | {lm:5.0f} "
                  f"{np.percentile(lut_us.wall, 90):5.0f} {lc:5.0f} | {cm:6.0f} "
                  f"{np.percentile(cv_us.wall, 90):6.0f} {cc:6.0f} | "
                  f"{cm / lm:4.1f}x/{cc / lc:4.1f}x | {mean_max(dist[('lut', 'camera')]):>11} "
                  f"{mean_max(dist[('lut', 'top-left')]):>9} | "
                  f"{mean_max(dist[('cv', 'camera')]):>10} {mean_max(dist[('cv', 'top-left')]):>9} "
                  f"| {found['lut']:4.0%}/{found['cv']:.0%}")
        for pipe, label in (("lut", "LUT"), ("cv", "OpenCV")):
            for s in SITINGS:
                dx, dy = bias[len(classifiers)][(pipe, s)]
                bias_lines.append(f"  {size:<5} {label:<7} {s:<9} mean offset (dx, dy) = "
                                  f"({dx:+.3f}, {dy:+.3f}) px")
    print("found = share of (frame, colour) located by LUT/OpenCV, camera siting")
    print("signed centroid offsets, 8 colours (found - true; + is right/down):")
    print("\n".join(bias_lines))
    print(f"after the run: {load()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
