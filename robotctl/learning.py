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
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path

from robotctl.errors import RobotctlError
from robotctl.learners.base import Experience, Learner, Policy

log = logging.getLogger(__name__)


class LearnerError(RobotctlError):
    """The learner thread failed or stopped answering; the message says how."""


class LearnerThread:
    """Runs ``learner.learn`` on a background thread; see the module docstring.

    Args:
        learner: the model to train; only this thread touches it once started.
        lockstep: wait in ``offer`` until each experience is learned (see module docstring).
        timeout_s: longest ``offer`` waits in lockstep, and ``stop`` waits for the thread, s.
    """

    def __init__(self, learner: Learner, *, lockstep: bool, timeout_s: float = 60.0) -> None:
        self.learner = learner
        self.lockstep = lockstep
        self.timeout_s = timeout_s
        self.offered = 0
        self.learned = 0
        self.dropped = 0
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
                done = self._cond.wait_for(
                    lambda: self._error is not None or (self._pending is None and not self._busy),
                    self.timeout_s,
                )
                self._raise_if_failed()
                if not done:
                    raise LearnerError(
                        f"learner did not finish an update within {self.timeout_s} s"
                    )
        return True

    def save(self, path: Path, *, extra: dict | None = None) -> None:
        """Checkpoint the learner between updates: waits (up to ``timeout_s``) for the update in
        progress, and keeps the next from starting until the file is written."""
        with self._cond:
            idle = self._cond.wait_for(
                lambda: self._error is not None or (self._pending is None and not self._busy),
                self.timeout_s,
            )
            self._raise_if_failed()
            if not idle:
                raise LearnerError(f"learner still busy after {self.timeout_s} s; not saved")
            self.learner.save(path, extra=extra)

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
            raise LearnerError(f"learner thread failed: {self._error!r}") from self._error

    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._stopping or self._pending is not None)
                if self._pending is None:
                    return
                experience, self._pending, self._busy = self._pending, None, True
            try:
                self.learner.learn(experience)
                self._policy = self.learner.snapshot()
            except BaseException as e:  # handed to the control thread by offer()/stop()
                log.exception("learner thread failed")
                with self._cond:
                    self._error, self._busy = e, False
                    self._cond.notify_all()
                return
            with self._cond:
                self.learned += 1
                self._busy = False
                self._cond.notify_all()
