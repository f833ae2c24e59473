"""The on-board daemon behind ``robotctl run``: systemd notify and watchdog, signals, the
control socket, resume, and reconnection when the robot link is lost.

Life of the daemon:

1. The config is validated completely (``load_config``) before anything is opened; the run
   always uses the realtime clock.
2. The control socket is served (``$RUNTIME_DIRECTORY``, see :mod:`robotctl.control`).
3. ``build()`` opens the driver and camera in the run directory (``$STATE_DIRECTORY``),
   resuming the run there from its newest valid checkpoint; then ``READY=1``.
4. The agent loop runs. Its step hook, on the control thread itself, sends ``WATCHDOG=1`` (so a
   stalled loop is restarted by systemd, not a stalled helper thread), ``STATUS=`` once a second,
   and honours pause and stop. A real robot's reset waits for ``reset-done``.
5. A lost robot link ends the episode (recorded, outcome "disconnected"), closes the run, and
   ``build()`` is retried with a doubling back-off while the watchdog is fed; the run continues.
6. SIGTERM, SIGINT or ``stop``: the episode in progress is recorded ("interrupted"), the motors
   stop, the store is flushed, a checkpoint written; exit 0.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from robotctl.build import Run, build, latest_checkpoint
from robotctl.config import RunConfig
from robotctl.control import ControlServer
from robotctl.env import describe
from robotctl.errors import DriverError
from robotctl.loop import StepRecord
from robotctl.sdnotify import Notifier
from robotctl.tasks.base import Start

log = logging.getLogger(__name__)

STATUS_PERIOD_S = 1.0
LATENCY_WINDOW = 1000  # control steps the status's loop latency p99 is taken over


class StopRequested(KeyboardInterrupt):
    """``robotctl ctl stop``: unwinds the loop like SIGTERM."""


def _first_dir(value: str | None) -> Path | None:
    """systemd passes ``$STATE_DIRECTORY`` as a colon-separated list; use the first."""
    return Path(value.split(":")[0]) if value else None


@dataclasses.dataclass(frozen=True)
class Paths:
    """Where the daemon keeps its run directory and its control socket."""

    run_dir: Path
    socket: Path

    @classmethod
    def resolve(cls, config: RunConfig, environ: dict[str, str]) -> Paths:
        d = config.daemon
        state = _first_dir(environ.get("STATE_DIRECTORY")) or Path.cwd()
        run_dir = state / d.run_dir
        runtime = _first_dir(environ.get("RUNTIME_DIRECTORY")) or run_dir
        return cls(run_dir, runtime / d.socket)


class Daemon:
    """One ``robotctl run``; see the module docstring.

    Args:
        config: the validated configuration (its clock is forced to "realtime").
        source: the config file, named in messages.
        environ: the process environment (systemd's variables are read here, once).
    """

    def __init__(self, config: RunConfig, source: str, environ: dict[str, str]) -> None:
        self.config = dataclasses.replace(
            config, run=dataclasses.replace(config.run, clock="realtime"))
        self.source = source
        self.paths = Paths.resolve(self.config, environ)
        self.notifier = Notifier.from_environ(environ)
        interval = self.notifier.watchdog_interval_s()
        self.watchdog_s = interval if interval is not None else None
        self._lock = threading.Lock()
        self._status: dict[str, Any] = {"state": "starting", "link": "connecting"}
        self._paused = threading.Event()
        self._stop = threading.Event()
        self._reset_done = threading.Event()
        self._next_ping = 0.0
        self._next_status = 0.0
        self._run: Run | None = None
        self._loop_ms: collections.deque[float] = collections.deque(maxlen=LATENCY_WINDOW)

    # -- the control socket's side (server thread) --------------------------------------------
    def handle(self, command: str) -> dict[str, Any]:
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
        with self._lock:
            answer = dict(self._status, paused=self._paused.is_set(),
                          stopping=self._stop.is_set())
        window = list(self._loop_ms)  # a copy: the control thread appends meanwhile
        answer["loop_p99_ms"] = round(float(np.percentile(window, 99)), 3) if window else None
        return answer

    # -- the control thread -------------------------------------------------------------------
    def serve(self) -> int:
        """Run until the run is complete (0), or a signal or ``stop`` ends it (0)."""
        self.paths.run_dir.parent.mkdir(parents=True, exist_ok=True)
        if not self.paths.socket.parent.exists():
            self.paths.socket.parent.mkdir(parents=True, exist_ok=True)
        with ControlServer(self.paths.socket, mode=self.config.daemon.socket_mode,
                           handle=self.handle):
            log.info("control socket %s", self.paths.socket)
            try:
                return self._serve()
            except KeyboardInterrupt as e:
                why = "stop command" if isinstance(e, StopRequested) else "signal"
                log.info("stopped by %s; motors stopped, store flushed, checkpoint written",
                         why)
                return 0
            finally:
                self.notifier.stopping()

    def _serve(self) -> int:
        wait = self.config.daemon.reconnect_min_s
        ready = False
        while True:
            try:
                run = self._open()
            except DriverError as e:
                log.error("cannot open the robot link: %s", e)
                self._set(state="reconnecting", link="down", error=str(e))
                if not ready:  # no robot at boot yet: keep systemd's start timeout at bay
                    self.notifier.notify(EXTEND_TIMEOUT_USEC=int((wait + 30) * 1e6))
                self._sleep(wait)
                wait = min(2 * wait, self.config.daemon.reconnect_max_s)
                continue
            wait = self.config.daemon.reconnect_min_s
            with run:
                self._run = run
                if not ready:
                    self.notifier.ready()
                    ready = True
                self._set(state="running", link="connected", error=None)
                try:
                    summary = run.execute(keep_partial=True)
                except DriverError as e:
                    log.error("robot link lost: %s; reconnecting", e)
                    self._set(state="reconnecting", link="down", error=str(e))
                    continue
                finally:
                    self._run = None
            log.info("run complete: %d episodes in %s", len(summary["episodes"]),
                     self.paths.run_dir)
            return 0

    def _open(self) -> Run:
        resume = (self.paths.run_dir / "run.db").exists()
        run = build(self.config, out=self.paths.run_dir, resume=resume,
                    resetter=SocketResetter(self), source=self.source)
        if resume:
            checkpoint, episodes = latest_checkpoint(self.paths.run_dir)
            log.info("resumed the run in %s after %d episodes (%s)", self.paths.run_dir,
                     episodes, checkpoint.name if checkpoint else "no checkpoint yet")
        else:
            log.info("started a new run in %s", self.paths.run_dir)
        run.controller.hooks.append(self.on_step)
        return run

    def on_step(self, record: StepRecord) -> None:
        """After every step, on the control thread: watchdog, status, pause and stop."""
        loop = self.config.loop
        loop_ms = 1000 * (sum(record.timings.values()) - loop.action_time_s
                          - loop.settle_time_s)
        self._loop_ms.append(loop_ms)
        run = self._run
        if run is not None:
            offered = run.thread.offered
            self._set(episode=record.episode, step=record.step, last_loop_ms=round(loop_ms, 3),
                      drop_rate=round(run.thread.dropped / offered, 4) if offered else 0.0,
                      learner={"offered": offered, "learned": run.thread.learned,
                               "dropped": run.thread.dropped},
                      action=[round(float(a), 3) for a in record.experience.action])
        self.tick()
        while self._paused.is_set() and not self._stop.is_set():
            self._set(state="paused")
            self._sleep(0.1)
        if self._status.get("state") == "paused":
            self._set(state="running")
        if self._stop.is_set():
            raise StopRequested("stop command")

    def tick(self) -> None:
        """Feed the watchdog and publish STATUS= when due (control thread only)."""
        now = time.monotonic()
        if self.watchdog_s is not None and now >= self._next_ping:
            self.notifier.watchdog()
            self._next_ping = now + self.watchdog_s
        if now >= self._next_status:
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
            if self._stop.is_set():
                raise StopRequested("stop command")
            self._stop.wait(min(left, 0.1))

    def _set(self, **fields: Any) -> None:
        with self._lock:
            self._status.update(fields)

    def wait_for_reset(self, start: Start, episode: int) -> None:
        """A real robot's reset: ask through the socket, wait for ``reset-done``."""
        prompt = f"episode {episode + 1}: put the robot {describe(start)}"
        log.info("%s, then run: robotctl ctl reset-done", prompt)
        self._reset_done.clear()
        self._set(state="waiting for reset", waiting_reset=prompt)
        timeout = self.config.daemon.reset_timeout_s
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
    """The daemon's Resetter: the control socket's ``reset-done`` answers the prompt."""

    def __init__(self, daemon: Daemon) -> None:
        self.daemon = daemon

    def reset(self, start: Start, *, episode: int, seed: int) -> None:
        self.daemon.wait_for_reset(start, episode)
