"""The on-board daemon behind ``robotctl run``: systemd notify and watchdog, signals, the
control socket, resume, and reconnection when the robot link is lost.

Life of the daemon:

1. The config is validated completely (``load_config``) before anything is opened; the run
   always uses the realtime clock.
2. The control socket is served (``$RUNTIME_DIRECTORY``, see :mod:`robotctl.daemon.control`).
3. ``build()`` opens the driver and camera in the run directory (``$STATE_DIRECTORY``),
   resuming the run there from its newest valid checkpoint; then ``READY=1``.
4. The agent loop runs. Its step hook, on the control thread itself, sends ``WATCHDOG=1`` (so a
   stalled loop is restarted by systemd, not a stalled helper thread), ``STATUS=`` once a second,
   and honours pause and stop. A real robot's reset waits for ``reset-done``.
5. A lost robot link ends the episode (recorded, outcome "disconnected"), closes the run, and
   ``build()`` is retried with a doubling back-off while the watchdog is fed; the run continues.
6. SIGTERM, SIGINT or ``stop``: the episode in progress is recorded ("interrupted"), the motors
   stop, the store is flushed, a checkpoint written; exit 0.
7. The control socket's server thread dies (a bug: every bad client is bounded, see
   :class:`~robotctl.daemon.control.ControlServer`): as 6, then exit 1 with one line.

The control socket's side (status, pause, stop, resets, the view feed) is
:class:`robotctl.daemon.live.LiveRun`, which ``robotctl sim --view`` shares.
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

from robotctl.daemon.control import ControlServer
from robotctl.daemon.live import (
    LATENCY_WINDOW,
    STATUS_PERIOD_S,
    ControlFailed,
    LiveRun,
    SocketResetter,
    StopRequested,
)
from robotctl.daemon.sdnotify import Notifier
from robotctl.errors import ControlError, DriverError
from robotctl.loop.env import SimResetter
from robotctl.runs.build import build
from robotctl.runs.checkpoints import latest_checkpoint
from robotctl.runs.config import RunConfig
from robotctl.runs.run import Run

log = logging.getLogger(__name__)

__all__ = ["LATENCY_WINDOW", "STATUS_PERIOD_S", "Daemon", "Paths", "SocketResetter",
           "StopRequested"]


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


class Daemon(LiveRun):
    """One ``robotctl run``; see the module docstring.

    Args:
        config: the validated configuration (its clock is forced to "realtime").
        source: the config file, named in messages.
        environ: the process environment (systemd's variables are read here, once).
        confirm_resets: on the simulator too, wait for ``reset-done`` before every episode
            (then the simulator places the robot): the real robot's protocol, rehearsed.
    """

    def __init__(self, config: RunConfig, source: str, environ: dict[str, str], *,
                 confirm_resets: bool = False) -> None:
        self.config = dataclasses.replace(
            config, run=dataclasses.replace(config.run, clock="realtime"))
        super().__init__(self.config.loop, notifier=Notifier.from_environ(environ),
                         reset_timeout_s=self.config.daemon.reset_timeout_s)
        self.source = source
        self.confirm_resets = confirm_resets
        self.paths = Paths.resolve(self.config, environ)

    # -- the control thread -------------------------------------------------------------------
    def serve(self) -> int:
        """Run until the run is complete (0), or a signal or ``stop`` ends it (0).

        Raises ControlError (after the motors stopped and the episode was recorded) when the
        control socket's server thread died: exit 1, and systemd starts the daemon again.
        """
        self.paths.run_dir.parent.mkdir(parents=True, exist_ok=True)
        if not self.paths.socket.parent.exists():
            self.paths.socket.parent.mkdir(parents=True, exist_ok=True)
        with ControlServer(self.paths.socket, mode=self.config.daemon.socket_mode,
                           handle=self.handle, on_failure=self.fail):
            log.info("control socket %s", self.paths.socket)
            try:
                return self._serve()
            except ControlFailed as e:
                raise ControlError(f"{self.paths.socket}: {e}; motors stopped, store flushed, "
                                   "checkpoint written") from None
            except KeyboardInterrupt as e:
                why = "stop command" if isinstance(e, StopRequested) else "signal"
                log.info("stopped by %s; motors stopped, store flushed, checkpoint written",
                         why)
                return 0
            finally:
                self.notifier.stopping()
                self.close()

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
                self.attach(run)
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
                    self.attach(None)
            log.info("run complete: %d episodes in %s", len(summary["episodes"]),
                     self.paths.run_dir)
            return 0

    def _open(self) -> Run:
        resume = (self.paths.run_dir / "run.db").exists()
        run = build(self.config, out=self.paths.run_dir, resume=resume,
                    resetter=SocketResetter(self), source=self.source)
        if self.confirm_resets and isinstance(run.env.resetter, SimResetter):
            run.env.resetter = SocketResetter(self, then=run.env.resetter)
        if resume:
            checkpoint, episodes = latest_checkpoint(self.paths.run_dir)
            log.info("resumed the run in %s after %d episodes (%s)", self.paths.run_dir,
                     episodes, checkpoint.name if checkpoint else "no checkpoint yet")
        else:
            log.info("started a new run in %s", self.paths.run_dir)
        return run
