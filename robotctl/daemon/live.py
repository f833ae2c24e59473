"""A running controller as its control socket sees it: status, pause, stop, resets, the view feed.

:class:`LiveRun` is the control-socket side of a run, shared by the daemon (``robotctl run``,
:class:`robotctl.daemon.service.Daemon` extends it) and ``robotctl sim --view``: one protocol, one
server (:class:`robotctl.daemon.control.ControlServer`), whichever command drives the robot.

Two threads meet here:

* the **control thread** calls :meth:`LiveRun.on_step` after every step (a step hook): it feeds
  the watchdog, updates the status, hands the step to the
  :class:`~robotctl.daemon.view_feed.ViewFeed` (one reference), and honours pause and stop;
* the **server thread** calls :meth:`LiveRun.handle` for every request. It reads the status under
  a lock the control thread holds only to update a dict, sets events, and encodes the view
  feed's latest step when a view asks (``snapshot``). It never makes the control thread wait.
  Should it die, :meth:`LiveRun.fail` makes the control thread raise :class:`ControlFailed` at
  its next step or wait: the robot stops rather than drive on with nobody able to stop it.

The status's loop latency (``last_loop_ms``, ``loop_p99_ms``) is a step's own time: its stages
but the action, plus whatever the action took beyond its measured moves and settling; >= 0.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from robotctl.daemon.control import EPISODES_PER_ANSWER
from robotctl.daemon.sdnotify import Notifier
from robotctl.daemon.view_feed import ViewFeed
from robotctl.loop.controller import StepRecord
from robotctl.loop.env import LoopConfig, Resetter, describe
from robotctl.tasks.base import Start

if TYPE_CHECKING:
    from robotctl.runs.run import Run

log = logging.getLogger(__name__)

STATUS_PERIOD_S = 1.0
LATENCY_WINDOW = 1000  # control steps the status's loop latency p99 is taken over


class StopRequested(KeyboardInterrupt):
    """``robotctl ctl stop`` (or the view's stop button): unwinds the loop like SIGTERM."""


class ControlFailed(KeyboardInterrupt):
    """The control socket's server thread died: unwinds the loop like SIGTERM (the episode is
    kept, the motors stop), then the command fails; nobody could stop the robot otherwise."""


class LiveRun:
    """The control-socket side of a run; see the module docstring.

    Args:
        loop: the run's step timing (the loop latency is a step's time beyond its action).
        notifier: systemd's notify socket (watchdog, STATUS=); a no-op one by default.
        reset_timeout_s: how long :meth:`wait_for_reset` waits for ``reset-done`` (0: for ever).
        realtime: actions take their time on the wall clock (the daemon, ``--clock realtime``);
            with the lockstep clock the loop latency leaves the action out altogether.
    """

    def __init__(self, loop: LoopConfig, *, notifier: Notifier | None = None,
                 reset_timeout_s: float = 0.0, realtime: bool = True) -> None:
        self.loop = loop
        self.realtime = realtime
        self.notifier = notifier if notifier is not None else Notifier(None)
        self.reset_timeout_s = reset_timeout_s
        interval = self.notifier.watchdog_interval_s()
        self.watchdog_s = interval if interval is not None else None
        self._lock = threading.Lock()
        self._status: dict[str, Any] = {"state": "starting", "link": "connecting"}
        self._paused = threading.Event()
        self._stop = threading.Event()
        self._reset_done = threading.Event()
        self._failure: BaseException | None = None
        self._moved_s = 0.0  # the run's Motion.moved_s at the previous step
        self._next_ping = 0.0
        self._next_status = 0.0
        self._run: Run | None = None
        self._results: list = []  # the episodes of the latest run attached (EpisodeResult)
        self._evaluation: list = []  # its greedy evaluation episodes so far (EpisodeResult)
        self._loop_ms: collections.deque[float] = collections.deque(maxlen=LATENCY_WINDOW)
        self.feed: ViewFeed | None = None

    def attach(self, run: Run | None) -> None:
        """The run being driven now (None between runs, e.g. while reconnecting); adds
        :meth:`on_step` to its controller's hooks."""
        if run is not None:
            if self.on_step not in run.controller.hooks:
                run.controller.hooks.append(self.on_step)
            if self.feed is None or self.feed.classifier is not run.env.classifier:
                if self.feed is not None:
                    self.feed.stop()
                self.feed = ViewFeed(run.env.classifier).start()
            if run.env.camera is not None:  # live frames while the robot moves
                run.env.motion.watcher = self.feed.previews(run.env.camera)
            self._results, self._evaluation = run.results, run.evaluation
            self._moved_s = run.env.motion.moved_s
        self._run = run

    def fail(self, error: BaseException) -> None:
        """The control socket's server thread died of ``error`` (any thread): the control
        thread raises :class:`ControlFailed` at its next step or wait (within 0.1 s)."""
        self._failure = error
        self._stop.set()  # ends a pause or a wait at once

    def close(self) -> None:
        """Stop the view feed's thread; idempotent."""
        if self.feed is not None:
            self.feed.stop()

    # -- the control socket's side (server thread) --------------------------------------------
    def handle(self, command: str, request: dict[str, Any] | None = None) -> dict[str, Any]:
        """Answer one control-socket request (see robotctl/control.py for the protocol)."""
        if command == "pause":
            self._paused.set()
        elif command == "resume":
            self._paused.clear()
        elif command == "stop":
            self._stop.set()
        elif command == "reset-done":
            with self._lock:
                waiting = self._status.get("waiting_reset")
            if not waiting:
                return {"ok": False, "error": "not waiting for a reset"}
            self._reset_done.set()
        elif command == "episodes":
            return self._episodes(request or {})
        answer = self.status()
        if command == "snapshot":
            feed = self.feed
            answer["view"] = feed.snapshot() if feed is not None else None
        return answer

    def status(self) -> dict[str, Any]:
        """The status fields of every answer: state, link, episode, step, drop rate, ..."""
        with self._lock:
            answer = dict(self._status, paused=self._paused.is_set(),
                          stopping=self._stop.is_set())
        window = list(self._loop_ms)  # a copy: the control thread appends meanwhile
        answer["loop_p99_ms"] = round(float(np.percentile(window, 99)), 3) if window else None
        answer["episodes_done"] = len(self._results)
        return answer

    def _episodes(self, request: dict[str, Any]) -> dict[str, Any]:
        since = request.get("since", 0)
        if isinstance(since, bool) or not isinstance(since, int) or since < 0:
            return {"ok": False, "error": f"since: expected an integer >= 0, got {since!r}"}
        results = self._results
        total = len(results)  # the control thread only appends: rows below total are final
        rows = [e.to_json() for e in results[since:min(total, since + EPISODES_PER_ANSWER)]]
        evaluation = [e.to_json() for e in list(self._evaluation)]  # at most eval_episodes
        return {"total": total, "episodes": rows, "evaluation": evaluation}

    # -- the control thread -------------------------------------------------------------------
    def on_step(self, record: StepRecord) -> None:
        """After every step, on the control thread: watchdog, status, view feed, pause, stop."""
        run = self._run
        loop_ms = 1000 * self._loop_s(record, run)
        self._loop_ms.append(loop_ms)
        if run is not None:
            offered = run.thread.offered
            self._set(episode=record.episode, step=record.step, last_loop_ms=round(loop_ms, 3),
                      drop_rate=round(run.thread.dropped / offered, 4) if offered else 0.0,
                      learner={"offered": offered, "learned": run.thread.learned,
                               "dropped": run.thread.dropped},
                      action=[round(float(a), 3) for a in record.experience.action])
            feed = self.feed
            if feed is not None:
                feed.offer(record, run.env.last_frame, run.thread.current())
        self.tick()
        while self._paused.is_set() and not self._stop.is_set():
            self._set(state="paused")
            self._sleep(0.1)
        if self._status.get("state") == "paused":
            self._set(state="running")
        self._check_stop()

    def _loop_s(self, record: StepRecord, run: Run | None) -> float:
        """The step's own time, s, >= 0: every stage but the action, plus what the action took
        beyond its moves (as measured: :attr:`robotctl.tasks.motion.Motion.moved_s`) and the
        settling. Never the stage sum less the nominal action time: a realtime simulator's
        clock takes the time spent between steps out of the next hold."""
        others = sum(t for stage, t in record.timings.items() if stage != "act")
        if not self.realtime:  # a simulated action takes no wall time to speak of: leave it out
            return others
        if run is not None:
            moved, self._moved_s = run.env.motion.moved_s - self._moved_s, run.env.motion.moved_s
        else:
            moved = self.loop.action_time_s
        beyond = record.timings.get("act", 0.0) - moved - self.loop.settle_time_s
        return others + max(0.0, beyond)

    def _check_stop(self) -> None:
        """Raise ControlFailed or StopRequested when due (control thread only)."""
        if self._failure is not None:
            raise ControlFailed(f"the control socket failed: {self._failure!r}")
        if self._stop.is_set():
            raise StopRequested("stop command")

    def tick(self) -> None:
        """Feed the watchdog and publish STATUS= when due (control thread only)."""
        now = time.monotonic()
        if self.watchdog_s is not None and now >= self._next_ping:
            self.notifier.watchdog()
            self._next_ping = now + self.watchdog_s
        if now >= self._next_status and self.notifier.enabled:
            self._next_status = now + STATUS_PERIOD_S
            with self._lock:
                s = dict(self._status)
            text = (f"{s.get('state')}: episode {s.get('episode', 0)}, step {s.get('step', 0)}, "
                    f"drop rate {100 * s.get('drop_rate', 0.0):.1f}%, link {s.get('link')}")
            if s.get("error"):
                text += f" ({s['error']})"
            self.notifier.status(text)

    def _sleep(self, seconds: float) -> None:
        """Wait on the control thread, feeding the watchdog; a stop ends the wait."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self.tick()
            self._check_stop()
            self._stop.wait(min(left, 0.1))

    def set_status(self, **fields: Any) -> None:
        """Update status fields (any thread)."""
        with self._lock:
            self._status.update(fields)

    _set = set_status

    def wait_for_reset(self, start: Start, episode: int) -> None:
        """A real robot's reset: ask through the socket, wait for ``reset-done``."""
        prompt = f"episode {episode + 1}: put the robot {describe(start)}"
        log.info("%s, then run: robotctl ctl reset-done", prompt)
        self._reset_done.clear()
        self._set(state="waiting for reset", waiting_reset=prompt)
        timeout = self.reset_timeout_s
        end = time.monotonic() + timeout if timeout > 0 else None
        try:
            while not self._reset_done.is_set():
                if end is not None and time.monotonic() >= end:
                    log.warning("no reset-done within %g s; starting episode %d as it is",
                                timeout, episode + 1)
                    break
                self._sleep(0.1)
        finally:
            self._set(state="running", waiting_reset=None)


class SocketResetter:
    """The daemon's Resetter: the control socket's ``reset-done`` answers the prompt.

    Args:
        live: whose socket asks.
        then: a resetter to run after the answer (``robotctl run --confirm-resets`` on the
            simulator: the person confirms, then the simulator places the robot).
    """

    def __init__(self, live: LiveRun, *, then: Resetter | None = None) -> None:
        self.live, self.then = live, then

    def reset(self, start: Start, *, episode: int, seed: int) -> None:
        self.live.wait_for_reset(start, episode)
        if self.then is not None:
            self.then.reset(start, episode=episode, seed=seed)
