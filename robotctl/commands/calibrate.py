"""``robotctl calibrate``: build a colour classifier from sample images and write it to a file."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import numpy as np

from robotctl.commands import check_out
from robotctl.errors import CalibrationError, ConfigError
from robotctl.vision import ColourClassifier
from robotctl.vision.calibrate import (
    check_one_colour,
    read_frame,
    read_mask,
    samples_in_mask,
    samples_in_rect,
)

HELP = "build a colour classifier from sample images and write it to a file"
EXAMPLE = (
    "robotctl calibrate --image ceiling.png --rect red=120,80,30,30 --rect green=40,60,24,24 "
    "--image dim.png --mask red=dim_red.png --out colours.npz"
)

_RECT = re.compile(r"^([^=]+)=(\d+),(\d+),(\d+),(\d+)$")
_MASK = re.compile(r"^([^=]+)=(.+)$")
_SIZE = re.compile(r"^(\d+)x(\d+)$")


class _InOrder(argparse.Action):
    """Keeps --image, --rect and --mask in command-line order (a region needs its image)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: object, option_string: str | None = None) -> None:
        steps = list(getattr(namespace, "steps", None) or [])
        steps.append((self.dest, values))
        namespace.steps = steps


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = (
        f"{HELP}.\n\nEach --rect and --mask takes samples of a colour from the --image given "
        "before it;\na colour may be sampled in several images, and every colour sampled "
        "becomes one\nclass (at most 8). PNG/JPEG files are converted to I420 with OpenCV; "
        "raw .yuv/.i420\nfiles are I420 bytes of --size. A colour whose samples hold two "
        "colours, a raw\nframe whose rows do not line up at --size, and an --out that is an "
        "input or in a\nmissing folder are refused."
    )
    p.set_defaults(steps=None)
    p.add_argument("--image", action=_InOrder, metavar="PATH",
                   help="a sample image (PNG, JPEG, or raw I420 .yuv/.i420 with --size)")
    p.add_argument("--rect", action=_InOrder, metavar="NAME=X,Y,W,H",
                   help="colour NAME fills this rectangle of the previous image (pixels: "
                   "left, top, width, height)")
    p.add_argument("--mask", action=_InOrder, metavar="NAME=PATH",
                   help="colour NAME is where the mask image PATH is non-zero (same size)")
    p.add_argument("--size", metavar="WxH", help="frame size of raw I420 images, e.g. 320x240")
    p.add_argument("--threshold", type=float, default=3.0, metavar="D",
                   help="Mahalanobis distance below which a pixel is a colour (default 3.0)")
    p.add_argument("--min-pixels", type=int, default=10, metavar="N",
                   help="fewest chroma pixels a colour needs for a centroid (default 10)")
    p.add_argument("--out", required=True, type=Path, metavar="PATH",
                   help="classifier file to write (.npz); its folder must exist")


def _parse_size(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    m = _SIZE.match(text)
    if m is None:
        raise ConfigError(f"--size {text!r}: expected WxH, e.g. 320x240")
    return int(m[1]), int(m[2])


def _inputs(steps: list[tuple[str, str]]) -> list[Path]:
    """The image and mask files the steps read (malformed steps are left to :func:`collect`)."""
    paths = []
    for kind, text in steps:
        if kind == "image":
            paths.append(Path(text))
        elif kind == "mask" and (m := _MASK.match(text)) is not None:
            paths.append(Path(m[2]))
    return paths


def collect(steps: list[tuple[str, str]], size: tuple[int, int] | None
            ) -> dict[str, list[tuple[str, np.ndarray]]]:
    """Samples per colour from the ordered --image/--rect/--mask steps.

    Returns:
        colour name -> ``(label, (N, 3) Y, U, V samples)`` per region, the label naming the image
        and the option, e.g. ``a.png --rect red=1,2,20,20``.
    """
    samples: dict[str, list[tuple[str, np.ndarray]]] = {}
    frame, image = None, None
    for kind, text in steps:
        if kind == "image":
            image = Path(text)
            frame = read_frame(image, size)
            continue
        pattern = _RECT if kind == "rect" else _MASK
        m = pattern.match(text)
        if m is None:
            form = "NAME=X,Y,W,H" if kind == "rect" else "NAME=PATH"
            raise ConfigError(f"--{kind} {text!r}: expected {form}")
        if frame is None:
            raise ConfigError(f"--{kind} {text!r}: give the --image it samples before it")
        try:
            if kind == "rect":
                got = samples_in_rect(frame, tuple(int(g) for g in m.groups()[1:]))
            else:
                got = samples_in_mask(frame, read_mask(Path(m[2])))
        except CalibrationError as e:
            raise CalibrationError(f"{image}: --{kind} {text}: {e}") from e
        samples.setdefault(m[1], []).append((f"{image} --{kind} {text}", got))
    return samples


def run(args: argparse.Namespace) -> int:
    steps = args.steps or []
    if not any(kind == "image" for kind, _ in steps):
        raise ConfigError("give at least one --image with a --rect or --mask after it")
    size = _parse_size(args.size)
    check_out(args.out, _inputs(steps))
    samples = collect(steps, size)
    if not samples:
        raise ConfigError("no --rect or --mask given: nothing to calibrate")
    for name, regions in samples.items():
        check_one_colour(name, regions)
    joined = {name: np.concatenate([s for _, s in regions]) for name, regions in samples.items()}
    clf = ColourClassifier.fit(joined, args.threshold, min_pixels=args.min_pixels)
    clf.save(args.out)
    for i, name in enumerate(clf.names):
        yuv = joined[name]
        hit = (clf.classify_exact(yuv) >> i) & 1
        hue, sat, value = clf.models[i].mean
        print(f"{name}: {len(yuv)} samples from {len(samples[name])} region(s), "
              f"hue {np.degrees(hue):.0f} deg, s {sat:.2f}, v {value:.2f}, "
              f"{100 * hit.mean():.1f}% classified {name}")
    print(f"wrote {args.out}")
    return 0
