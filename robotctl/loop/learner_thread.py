"""LearnerThread: learning in the background while the control thread drives.

The control thread hands each experience to :meth:`LearnerThread.offer` and reads the executing
policy with :meth:`LearnerThread.current`. The learner thread trains its own model, then publishes
a frozen snapshot by replacing one reference; the copy is made on the learner's side, so the
control thread never waits for it.

Two clocks:

* ``lockstep=False`` (realtime, the seed's behaviour): ``offer`` never blocks; an experience that
  arrives while the learner is still busy with the previous one is dropped and counted.
* ``lockstep=True`` (simulator default): ``offer`` waits until the experience is learned and the
  new snapshot published, so nothing is dropped and a seed gives the same numbers every time.

In realtime the learner keeps out of the control thread's way. Right after ``offer`` the control
thread chooses the next action and sends its wheel command: that is the latency that matters (the
sensing grows older meanwhile), and a learner thread starting at once takes the GIL whenever the
control thread lets go of it (numpy's matrix products, the link's I/O) and keeps it up to the
interpreter's switch interval (5 ms). So the learner waits ``holdoff_s`` (:data:`HOLDOFF_S`)
before each update, by when the command is out and the robot is carrying out the action, the
long wait of every step, and (on Linux) runs at a lower priority (``nice``: :data:`NICE`), so
that the control thread gets a core at once when it wakes. ``robotctl profile`` measures both
(BENCHMARKS.md). The holdoff delays each update; it costs experiences only when an action is
shorter than the holdoff and an update together.

:attr:`LearnerThread.update_times` keeps how long the latest updates took (``learn`` and the
snapshot's publication), for ``robotctl profile`` and the daemon's status.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import threading
import time
from collections import deque
from pathlib import Path
from typing import NamedTuple

from robotctl.errors import ConfigError, RobotctlError
from robotctl.learners.base import Experience, Learner, Policy

log = logging.getLogger(__name__)

HOLDOFF_S = 0.005
"""Realtime: seconds from an experience's arrival to its update (see the module docstring)."""
NICE = 10
"""Realtime, Linux: how much nicer than the control thread the learner thread runs."""


class LearnerError(RobotctlError):
    """The learner thread failed or stopped answering; the message says how."""


class UpdateTiming(NamedTuple):
    """How long one update took on the learner thread, s: ``learn()`` and the publication of the
    new snapshot (``snapshot()`` and the reference swap)."""

    learn_s: float
    publish_s: float


class LearnerThread:
    """Runs ``learner.learn`` on a background thread; see the module docstring.

    Args:
        learner: the model to train; only this thread touches it once started.
        lockstep: wait in ``offer`` until each experience is learned (see module docstring).
        timeout_s: longest ``offer`` waits in lockstep, and ``stop`` waits for the thread, s.
        history: how many of the latest updates :attr:`update_times` keeps.
        holdoff_s: realtime only: how long the learner waits after an experience arrives
            before it learns it, s, >= 0 (see the module docstring).
        nice: realtime only, Linux: niceness added to the learner thread's, 0 to 19.
    """

    def __init__(
        self, learner: Learner, *, lockstep: bool, timeout_s: float = 60.0, history: int = 4096,
        holdoff_s: float = HOLDOFF_S, nice: int = NICE,
    ) -> None:
        if not holdoff_s >= 0:
            raise ConfigError(f"holdoff_s: expected a duration >= 0 s, got {holdoff_s!r}")
        if not 0 <= nice <= 19:
            raise ConfigError(f"nice: expected an integer in [0, 19], got {nice!r}")
        self.learner = learner
        self.lockstep = lockstep
        self.timeout_s = timeout_s
        self.holdoff_s = 0.0 if lockstep else float(holdoff_s)
        self.nice = 0 if lockstep else int(nice)
        self.offered = 0
        self.learned = 0
        self.dropped = 0
        self.update_times: deque[UpdateTiming] = deque(maxlen=history)
        self._policy: Policy = learner.snapshot()
        self._cond = threading.Condition()
        self._pending: Experience | None = None
        self._busy = False
        self._error: BaseException | None = None
        self._stopping = False
        self._thread = threading.Thread(target=self._run, name="learner", daemon=True)

    def __enter__(self) -> LearnerThread:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        self._thread.start()

    def recent_updates(self) -> list[UpdateTiming]:
        """A copy of :attr:`update_times`, oldest first (at most ``history`` updates)."""
        with self._cond:
            return list(self.update_times)

    def updates_since(self, learned: int) -> tuple[int, list[UpdateTiming]]:
        """The number of updates so far, and the timings of those after the first ``learned``
        (as many as :attr:`update_times` still keeps), oldest first."""
        with self._cond:
            new = min(self.learned - learned, len(self.update_times))
            kept = list(self.update_times)
            return self.learned, kept[len(kept) - new:] if new > 0 else []

    def current(self) -> Policy:
        """The executing policy: the latest published snapshot (one reference read)."""
        return self._policy

    def offer(self, experience: Experience) -> bool:
        """Hand over one experience. Returns False if it was dropped (realtime, learner busy).

        Raises LearnerError if the learner thread has failed (or, in lockstep, did not finish
        within ``timeout_s``).
        """
        with self._cond:
            self._raise_if_failed()
            self.offered += 1
            if self._busy or self._pending is not None:
                self.dropped += 1
                return False
            self._pending = experience
            self._cond.notify_all()
            if self.lockstep:
                self._wait_idle("did not finish an update")
        return True

    def save(self, path: Path, *, extra: dict | None = None) -> None:
        """Checkpoint the learner between updates: waits (up to ``timeout_s``) for the update in
        progress, and keeps the next from starting until the file is written."""
        with self._cond:
            self._wait_idle("was still busy, not saved,")
            self.learner.save(path, extra=extra)

    def _wait_idle(self, what: str) -> None:
        """With the condition held: wait until no update is pending or running (or it failed)."""
        idle = self._cond.wait_for(
            lambda: self._error is not None or (self._pending is None and not self._busy),
            self.timeout_s,
        )
        self._raise_if_failed()
        if not idle:
            raise LearnerError(f"learner {what} within {self.timeout_s} s")

    def stop(self) -> None:
        """Finish the update in progress (if any), stop the thread, and re-raise its failure."""
        with self._cond:
            self._stopping = True
            self._cond.notify_all()
        if self._thread.is_alive():
            self._thread.join(self.timeout_s)
            if self._thread.is_alive():
                raise LearnerError(f"learner thread did not stop within {self.timeout_s} s")
        self._raise_if_failed()

    def _raise_if_failed(self) -> None:
        if self._error is not None:
            why = str(self._error) if isinstance(self._error, RobotctlError) else repr(self._error)
            raise LearnerError(f"learner thread failed: {why}") from self._error

    def _run(self) -> None:
        if self.nice and sys.platform.startswith("linux"):
            # Linux keeps a niceness per thread: this changes the learner thread's only
            with contextlib.suppress(OSError):
                tid = threading.get_native_id()
                os.setpriority(os.PRIO_PROCESS, tid,
                               os.getpriority(os.PRIO_PROCESS, tid) + self.nice)
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._stopping or self._pending is not None)
                if self._pending is None:
                    return
                experience, self._pending, self._busy = self._pending, None, True
                if self.holdoff_s:
                    self._cond.wait_for(lambda: self._stopping, self.holdoff_s)
            try:
                began = time.perf_counter()
                self.learner.learn(experience)
                learned = time.perf_counter()
                self._policy = self.learner.snapshot()
                timing = UpdateTiming(learned - began, time.perf_counter() - learned)
            except BaseException as e:  # handed to the control thread by offer()/stop()
                if not isinstance(e, RobotctlError):  # ours carry their message: no traceback
                    log.exception("learner thread failed")
                with self._cond:
                    self._error, self._busy = e, False
                    self._cond.notify_all()
                return
            with self._cond:
                self.learned += 1
                self.update_times.append(timing)
                self._busy = False
                self._cond.notify_all()
