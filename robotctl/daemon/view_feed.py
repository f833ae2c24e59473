"""The view feed: what ``robotctl view`` shows, published without slowing the control loop.

Three parties:

* the **control thread** calls :meth:`ViewFeed.offer` once per step with the step's record, the
  frame it sensed and the executing policy: one tuple into a latest-wins slot (a reference
  assignment, and an event set while a view is watching). Nothing is copied, encoded, queued or
  waited for; a slot nobody encodes is replaced by the next step's. While a view watches, the
  env's timed holds are sliced (:mod:`robotctl.tasks.motion`) and :meth:`ViewFeed.previews` takes a
  preview frame between slices, at most one per ``min_period_s``: the camera shows the robot
  moving, not only once per step. That capture is the control thread's one cost of a view (a
  simulated render, about 1 ms; a live camera's next frame), in time it would spend asleep.
* the **feed thread** (:meth:`ViewFeed.start`) encodes the newest slot (the frame tinted by the
  classifier, as JPEG; Q over a small grid of the action square; the wires) into JSON, at most
  once per :data:`MIN_PERIOD_S`, and only while a view has asked within :data:`WATCH_S`: with
  no view there is no work at all. Like the learner thread it waits :data:`HOLDOFF_S` after the
  step before it starts, so that it runs while the robot carries out the action rather than
  while the next command is chosen, and (on Linux) at a lower priority (:data:`NICE`). Most of
  its time is spent in OpenCV calls that release the GIL.
* the **control socket's server thread** calls :meth:`ViewFeed.snapshot` for a view's
  ``snapshot`` request: it marks the demand and returns the latest encoding, already JSON
  (:class:`robotctl.daemon.control.RawJSON`), so answering costs a copy, not an encoding.

The encoding reads only the frame (cameras never write a frame after capturing it), the frozen
policy snapshot (safe from any thread) and the record (frozen). A snapshot pairs the latest
decision (``seq``: state, action, Q) with the newest frame (``frame_seq``): the frame a step
sensed, with the centroids its state was made of, or a preview (``live``), classified here.
"""

from __future__ import annotations

import base64
import contextlib
import json
import logging
import math
import os
import sys
import threading
import time
from typing import Any, NamedTuple

import cv2
import numpy as np

from drivers.base import Camera, Frame
from robotctl.daemon.control import RawJSON
from robotctl.learners.base import Policy
from robotctl.loop.controller import StepRecord
from robotctl.tasks.motion import SLICE_S, HoldWatcher
from robotctl.vision import ColourClassifier

log = logging.getLogger(__name__)

MIN_PERIOD_S = SLICE_S
"""Fewest seconds between two encodings, one per slice of a watched hold (at most 12.5 a
second; a page polling every 0.09 s gets a new frame at most polls)."""
WATCH_S = 2.0
"""A view that has not asked for this long is gone: the feed stops encoding."""
HOLDOFF_S = 0.005
"""Seconds from a step's hand-over to its encoding (the learner thread's holdoff)."""
FRESH_WAIT_S = 0.25
"""Longest the feed waits for a fresh hand-over once its period is over."""
NICE = 10
"""Linux: how much nicer than the control thread the feed thread runs."""
PREVIEW_SLACK = 0.9
"""Previews come at most every ``PREVIEW_SLACK * min_period_s``, so that slices of the default
period, give or take the clock's jitter, each get one."""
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


class _Sensed(NamedTuple):
    """What a step sensed at its end: what the task measured."""

    episode: int
    step: int
    info: dict


class _Shown(NamedTuple):
    """The newest frame: a step's sensing (its detections) or a preview (detections None)."""

    seq: int
    frame: Frame
    detections: dict | None


class _Slot(NamedTuple):
    """One decision: what was sensed, and the step that acted on it."""

    seq: int
    sensed: _Sensed
    record: StepRecord
    policy: Policy


class ViewFeed:
    """The latest step, handed over by the control thread and encoded on the feed thread.

    Args:
        classifier: the run's colour classifier (tints the frame); None without a camera.
        min_period_s: fewest seconds between encodings.
        grid: points per axis of the value grid.
        holdoff_s: seconds from a step's hand-over to its encoding.
        nice: Linux: niceness added to the feed thread's, 0 to 19.

    Use as a context manager, or :meth:`start` and :meth:`stop`; :meth:`encode` works without
    the thread (tests).
    """

    def __init__(self, classifier: ColourClassifier | None, *,
                 min_period_s: float = MIN_PERIOD_S, grid: int = GRID,
                 holdoff_s: float = HOLDOFF_S, nice: int = NICE) -> None:
        self.classifier = classifier
        self.min_period_s, self.grid = min_period_s, grid
        self.holdoff_s, self.nice = holdoff_s, nice
        self.colours = class_colours(classifier.names) if classifier is not None else {}
        # per class-bit pattern: the BGR tint of its lowest class, and whether it is classified
        codes = np.arange(256)
        self._palette = np.zeros((256, 1, 3), np.uint8)  # cv2.LUT's shape for 3 channels
        self._classified = np.zeros(256, np.uint8)
        for i, rgb in reversed(list(enumerate(self.colours.values()))):
            has = (codes >> i) & 1 == 1
            self._palette[has, 0] = rgb[::-1]
            self._classified[has] = 255
        axis = np.linspace(-1.0, 1.0, grid)
        left, right = np.meshgrid(axis, axis)  # row i: right wheel axis[i]; column j: left
        self._actions = np.column_stack([left.ravel(), right.ravel()])
        self._seq = 0
        self._slot: _Slot | None = None
        self._sensed: _Sensed | None = None
        self._frame_seq = 0
        self._shown: _Shown | None = None
        self._previewed_at = -math.inf  # control thread: time.monotonic() of the last preview
        self._decision: dict[str, Any] = {}
        self._picture: dict[str, Any] = _NO_PICTURE
        self.encoded_frame_seq = -1
        self._watched = False  # a view asked within WATCH_S (read by the control thread)
        self._asked_at = -math.inf
        self._wake = threading.Event()
        self._stopping = threading.Event()
        self._encoded: RawJSON | None = None
        self.encoded_seq = -1
        self.encodings = 0  # how many steps were encoded (for tests and the bench)
        self._thread = threading.Thread(target=self._run, name="view-feed", daemon=True)

    # -- the control thread ---------------------------------------------------------------------
    def offer(self, record: StepRecord, frame: Frame | None, policy: Policy) -> None:
        """Hand over the latest step (control thread): reference assignments, never waits.

        A decision pairs what a step sensed (the record's distance) with the next step, which
        acted on it: its state, its action, random or greedy, and the policy that chose it
        (``record.policy``, else ``policy``). The first step of an episode acted on the
        reset's sensing, which no hook sees: it makes no decision to show. ``frame`` (with the
        record's detections) becomes the newest frame to show.
        """
        previous, self._sensed = self._sensed, _Sensed(record.episode, record.step, record.info)
        if frame is not None:
            self._show(frame, record.info.get("detections", {}))
        if (previous is None or previous.episode != record.episode
                or previous.step != record.step - 1):
            return
        self._seq += 1
        chose = record.policy if record.policy is not None else policy
        self._slot = _Slot(self._seq, previous, record, chose)
        if self._watched:
            self._wake.set()

    def previews(self, camera: Camera) -> HoldWatcher:
        """What the env's :class:`~robotctl.tasks.motion.Motion` calls between the slices of a hold:
        while a view watches, a preview from ``camera`` at most every ``min_period_s``."""
        return _Previews(self, camera)

    def _show(self, frame: Frame, detections: dict | None) -> None:
        self._frame_seq += 1
        self._shown = _Shown(self._frame_seq, frame, detections)

    # -- the server thread ----------------------------------------------------------------------
    def snapshot(self) -> RawJSON | None:
        """The latest encoded step as JSON (None before the first); marks a view as watching.

        A view that starts watching gets the step handed over last encoded at once."""
        self._asked_at = time.monotonic()
        if not self._watched:
            self._watched = True
            self._wake.set()
        return self._encoded

    # -- the feed thread ------------------------------------------------------------------------
    def start(self) -> ViewFeed:
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the feed thread; idempotent."""
        self._stopping.set()
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                log.warning("the view feed thread did not stop within %g s", timeout_s)

    def __enter__(self) -> ViewFeed:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        if self.nice and sys.platform.startswith("linux"):
            with contextlib.suppress(OSError):  # Linux keeps a niceness per thread
                tid = threading.get_native_id()
                os.setpriority(os.PRIO_PROCESS, tid,
                               os.getpriority(os.PRIO_PROCESS, tid) + self.nice)
        last = -math.inf
        while True:
            self._wake.wait(WATCH_S)
            if self._stopping.is_set():
                return
            self._wake.clear()
            if time.monotonic() - self._asked_at > WATCH_S:
                self._watched = False  # nobody looks: offer() stops waking us
                continue
            early = last + self.min_period_s - time.monotonic()
            if early > 0:
                # too soon after the last encoding: wait out the period, then for the next
                # hand-over, so that the holdoff below starts at a step (a paused or slow robot
                # hands nothing over: then go on after FRESH_WAIT_S)
                if self._stopping.wait(early):
                    return
                shown = self._shown
                if shown is None or shown.detections is not None or (
                        shown.seq == self.encoded_frame_seq):  # no live frame waiting
                    self._wake.clear()
                    self._wake.wait(FRESH_WAIT_S)
            if self._stopping.wait(self.holdoff_s):
                return
            slot, shown = self._slot, self._shown
            if slot is None or (slot.seq == self.encoded_seq and (
                    shown is None or shown.seq == self.encoded_frame_seq)):
                continue
            last = time.monotonic()
            try:
                self.publish()
            except Exception:  # a view must never take the robot down: log, go on
                log.exception("the view feed could not encode step %d", slot.seq)

    def publish(self) -> None:
        """Encode the latest decision and the newest frame as the answer to the next snapshot
        (nothing before the first decision); each part is encoded again only when it is new."""
        slot, shown = self._slot, self._shown
        if slot is None:
            return
        if slot.seq != self.encoded_seq:
            self._decision = self.encode(slot)
        if shown is not None and shown.seq != self.encoded_frame_seq:
            self._picture = self.picture(shown)
        self._encoded = RawJSON(json.dumps({**self._decision, **self._picture}, allow_nan=False))
        # only now: a reader of encoded_seq finds that encoding in the next snapshot
        self.encoded_seq = slot.seq
        if shown is not None:
            self.encoded_frame_seq = shown.seq
        self.encodings += 1

    def encode(self, slot: _Slot) -> dict[str, Any]:
        """One decision's part of the ``view`` field of a snapshot answer (robotctl/control.py):
        the state, the action taken in it, Q at that state."""
        r, sensed = slot.record, slot.sensed
        e = r.experience
        state = np.asarray(e.state, dtype=float)
        return {
            "seq": slot.seq, "episode": r.episode, "step": r.step,
            "state": [_finite(x) for x in state],
            "action": [_finite(x, 3) for x in e.action],
            "random": bool(r.explored), "explore_p": _finite(r.explore_p, 3),
            "distance": _finite(sensed.info.get("distance", math.nan)),
            "colours": {k: "#{:02x}{:02x}{:02x}".format(*c) for k, c in self.colours.items()},
            "value": self._value(slot.policy, state) if len(e.action) == 2 else None,
        }

    def picture(self, shown: _Shown) -> dict[str, Any]:
        """The newest frame's part: the tinted JPEG and the centroids in it (a preview's found
        here by the classifier, a sensing frame's those its state was made of)."""
        detections = shown.detections
        if detections is None:
            detections = self.classifier.centroids(shown.frame) if self.classifier else {}
        return {"frame_seq": shown.seq, "live": shown.detections is None,
                "centroids": {k: _point(v) for k, v in detections.items()},
                "frame": self._image(shown.frame)}

    def _image(self, frame: Frame) -> dict[str, Any]:
        """The frame as JPEG, classified pixels tinted: OpenCV calls on whole images (they
        release the GIL) and two table look-ups at chroma resolution."""
        data = frame.data
        h, w = data.shape[0] * 2 // 3, data.shape[1]
        bgr = cv2.cvtColor(data, cv2.COLOR_YUV2BGR_I420)
        if self.classifier is not None:
            bits = self.classifier.classify(data)
            if bits.any():
                size = (w, h)
                overlay = cv2.LUT(cv2.merge((bits, bits, bits)), self._palette)
                overlay = cv2.resize(overlay, size, interpolation=cv2.INTER_NEAREST)
                mask = cv2.resize(cv2.LUT(bits, self._classified), size,
                                  interpolation=cv2.INTER_NEAREST)
                tinted = cv2.addWeighted(bgr, 1.0 - TINT, overlay, TINT, 0.0)
                cv2.copyTo(tinted, mask, bgr)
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
        q = np.round(q, 4)
        grid = q.tolist() if np.isfinite(q).all() else [_finite(v) for v in q]
        return {"n": self.grid, "lo": -1.0, "hi": 1.0, "q": grid,
                "greedy": None if best is None else [_finite(x, 3) for x in best],
                "wires": wire_rows}


_NO_PICTURE: dict[str, Any] = {"frame_seq": None, "live": False, "centroids": {}, "frame": None}
"""The picture part of a run without a camera (or before its first frame)."""


class _Previews:
    """:meth:`ViewFeed.previews`: the control thread's side of the live frames."""

    def __init__(self, feed: ViewFeed, camera: Camera) -> None:
        self.feed, self.camera = feed, camera
        self.failed = False

    def watching(self) -> bool:
        return self.feed._watched and not self.failed

    def between(self) -> None:
        feed = self.feed
        now = time.monotonic()
        if not feed._watched or self.failed or (
                now - feed._previewed_at < PREVIEW_SLACK * feed.min_period_s):
            return
        feed._previewed_at = now
        try:
            frame = self.camera.preview()
        except Exception as e:  # the view's problem, not the robot's: the next capture tells
            self.failed = True
            log.warning("no more live frames for the view: %s", e)
            return
        if frame is not None:
            feed._show(frame, None)
            feed._wake.set()
