"""The view feed: what ``robotctl view`` shows, published without slowing the control loop.

Two sides, two threads:

* the **control thread** calls :meth:`ViewFeed.offer` once per step with the step's record, the
  frame it sensed and the executing policy: one tuple into a latest-wins slot (a reference
  assignment; nothing is copied, encoded, queued or locked). A slot nobody reads is replaced by
  the next step's.
* the **control socket's server thread** calls :meth:`ViewFeed.snapshot` when a view asks
  (``{"command": "snapshot"}``): if the slot holds a newer step than the last one encoded and
  :data:`MIN_PERIOD_S` has passed since, it encodes that step (the frame tinted by the
  classifier, as JPEG; Q over a small grid of the action square; the wires), otherwise it
  answers the last encoding again. So the work is bounded at 1 / MIN_PERIOD_S encodings a
  second however many views poll, and no view asking means no work at all.

The encoding reads only the frame (cameras never write a frame after capturing it), the frozen
policy snapshot (safe from any thread) and the record (frozen). It holds the GIL little: the
colour conversion, resize and JPEG encoding are OpenCV calls that release it.
"""

from __future__ import annotations

import base64
import math
import threading
import time
from typing import Any, NamedTuple

import cv2
import numpy as np

from drivers.base import Frame
from robotctl.learners.base import Policy
from robotctl.loop import StepRecord
from robotctl.vision import ColourClassifier

MIN_PERIOD_S = 0.08
"""Fewest seconds between two encodings (at most 12.5 a second; a page polling every 0.1 s
gets every poll a new frame)."""
GRID = 21
"""Points per axis of the value grid over [-1, 1]^2."""
QVGA = (320, 240)
JPEG_QUALITY = 80
TINT = 0.55
"""Weight of the class colour in a classified pixel of the view's image."""

COLOURS = {
    "red": (229, 57, 53), "green": (67, 160, 71), "blue": (30, 136, 229),
    "yellow": (253, 216, 53), "orange": (251, 140, 0), "magenta": (216, 27, 96),
    "purple": (142, 36, 170), "cyan": (0, 172, 193), "white": (245, 245, 245),
    "black": (33, 33, 33), "pink": (240, 98, 146), "brown": (121, 85, 72),
}
"""Tint of a colour class by name (RGB); other names take :data:`PALETTE`'s in turn."""
PALETTE = ((255, 112, 67), (102, 187, 106), (66, 165, 245), (255, 238, 88), (171, 71, 188),
           (38, 198, 218), (141, 110, 99), (189, 189, 189))


def class_colours(names: tuple[str, ...]) -> dict[str, tuple[int, int, int]]:
    """RGB tint of each class of a classifier."""
    return {n: COLOURS.get(n.lower(), PALETTE[i % len(PALETTE)]) for i, n in enumerate(names)}


def _finite(x: float, digits: int = 4) -> float | None:
    x = float(x)
    return round(x, digits) if math.isfinite(x) else None


def _point(p: tuple[float, float] | None) -> list[float] | None:
    return None if p is None else [round(float(p[0]), 2), round(float(p[1]), 2)]


class _Slot(NamedTuple):
    seq: int
    record: StepRecord
    frame: Frame | None
    policy: Policy


class ViewFeed:
    """The latest step, handed over by the control thread and encoded on demand.

    Args:
        classifier: the run's colour classifier (tints the frame); None without a camera.
        min_period_s: fewest seconds between encodings.
        grid: points per axis of the value grid.
    """

    def __init__(self, classifier: ColourClassifier | None, *,
                 min_period_s: float = MIN_PERIOD_S, grid: int = GRID) -> None:
        self.classifier = classifier
        self.min_period_s = min_period_s
        self.grid = grid
        self.colours = class_colours(classifier.names) if classifier is not None else {}
        axis = np.linspace(-1.0, 1.0, grid)
        left, right = np.meshgrid(axis, axis)  # row i: right wheel axis[i]; column j: left
        self._actions = np.column_stack([left.ravel(), right.ravel()])
        self._seq = 0
        self._slot: _Slot | None = None
        self._lock = threading.Lock()
        self._encoded: dict[str, Any] | None = None
        self._encoded_seq = -1
        self._encoded_at = -math.inf
        self.encodings = 0  # how many times a step was encoded (for tests and the bench)

    # -- the control thread ---------------------------------------------------------------------
    def offer(self, record: StepRecord, frame: Frame | None, policy: Policy) -> None:
        """Hand over the latest step (control thread): one reference assignment, never waits."""
        self._seq += 1
        self._slot = _Slot(self._seq, record, frame, policy)

    # -- the reading side -----------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any] | None:
        """The latest step encoded (see the module docstring); None before the first step."""
        with self._lock:
            slot, now = self._slot, time.monotonic()
            if (slot is not None and slot.seq != self._encoded_seq
                    and now - self._encoded_at >= self.min_period_s):
                self._encoded = self.encode(slot)
                self._encoded_seq, self._encoded_at = slot.seq, now
                self.encodings += 1
            return self._encoded

    def encode(self, slot: _Slot) -> dict[str, Any]:
        """One step as the ``view`` field of a snapshot answer (see robotctl/control.py)."""
        r = slot.record
        e = r.experience
        state = np.asarray(e.next_state, dtype=float)
        view: dict[str, Any] = {
            "seq": slot.seq, "episode": r.episode, "step": r.step,
            "state": [_finite(x) for x in state],
            "action": [_finite(x, 3) for x in e.action],
            "random": bool(r.explored), "explore_p": _finite(r.explore_p, 3),
            "reward": _finite(e.reward), "distance": _finite(r.info.get("distance", math.nan)),
            "done": bool(e.done), "outcome": r.info.get("outcome", ""),
            "centroids": {k: _point(v) for k, v in r.info.get("detections", {}).items()},
            "colours": {k: "#{:02x}{:02x}{:02x}".format(*c) for k, c in self.colours.items()},
            "frame": self._image(slot.frame) if slot.frame is not None else None,
            "value": self._value(slot.policy, state) if len(e.action) == 2 else None,
        }
        return view

    def _image(self, frame: Frame) -> dict[str, Any]:
        data = frame.data
        h, w = data.shape[0] * 2 // 3, data.shape[1]
        bgr = cv2.cvtColor(data, cv2.COLOR_YUV2BGR_I420)
        if self.classifier is not None:
            bits = self.classifier.classify(data)
            full = cv2.resize(bits, (w, h), interpolation=cv2.INTER_NEAREST)
            for i, name in enumerate(self.classifier.names):
                mask = (full & (1 << i)) != 0
                if mask.any():
                    rgb = self.colours[name]
                    colour = np.array(rgb[::-1], dtype=np.float32)
                    bgr[mask] = ((1 - TINT) * bgr[mask] + TINT * colour).astype(np.uint8)
        if w > QVGA[0]:
            size = (QVGA[0], max(2, round(h * QVGA[0] / w)))
            bgr = cv2.resize(bgr, size, interpolation=cv2.INTER_AREA)
        ok, jpeg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        if not ok:  # OpenCV always encodes a uint8 BGR image; keep the feed alive regardless
            return {"jpeg": None, "width": bgr.shape[1], "height": bgr.shape[0],
                    "source_size": [w, h]}
        return {"jpeg": base64.b64encode(jpeg.tobytes()).decode("ascii"),
                "width": bgr.shape[1], "height": bgr.shape[0], "source_size": [w, h]}

    def _value(self, policy: Policy, state: np.ndarray) -> dict[str, Any]:
        """Q over the grid, the wires if the policy has them, and the greedy action.

        ``policy.greedy`` is not called here: a policy may draw from the control thread's
        random stream in it (the random baseline does). The greedy action is the best wire
        (what wire fitting's ``greedy`` returns), else the grid's best point; None when every
        action is valued alike.
        """
        q = np.asarray(policy.q_values(state, self._actions), dtype=float)
        wires = getattr(policy, "wires", None)  # a WirePolicy (as robotctl plot value draws)
        wire_rows, best = None, None
        if wires is not None:
            u, wq = wires(state)
            u, wq = np.asarray(u, dtype=float), np.asarray(wq, dtype=float)
            wire_rows = [[_finite(a, 3), _finite(b, 3), _finite(v)]
                         for (a, b), v in zip(u[:, :2], wq, strict=True)]
            best = u[int(np.argmax(wq)), :2]
        elif np.isfinite(q).any() and np.nanmax(q) > np.nanmin(q):
            best = self._actions[int(np.nanargmax(q))]
        return {"n": self.grid, "lo": -1.0, "hi": 1.0, "q": [_finite(v) for v in q],
                "greedy": None if best is None else [_finite(x, 3) for x in best],
                "wires": wire_rows}
