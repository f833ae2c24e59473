"""The systemd notify protocol (``sd_notify(3)``) in a few lines, without libsystemd.

Under ``Type=notify`` systemd passes ``$NOTIFY_SOCKET``, a Unix datagram socket (a path, or an
abstract name when it starts with ``@``); a service reports its state by sending it one datagram
of newline-separated ``KEY=value`` lines: ``READY=1`` once it is up, ``STATUS=...`` for
``systemctl status``, ``WATCHDOG=1`` at least once per ``$WATCHDOG_USEC`` when ``WatchdogSec=`` is
set, ``STOPPING=1`` when it begins to shut down. Outside systemd the socket is unset and every
call is a no-op returning False, so the daemon needs no "am I under systemd?" branch::

    >>> notifier = Notifier.from_environ({})
    >>> notifier.ready(), notifier.watchdog_interval_s()
    (False, None)

The environment is read once, when the :class:`Notifier` is made, and never written: unlike
``sd_notify(unset_environment=1)`` we leave ``$NOTIFY_SOCKET`` to child processes, which
``NotifyAccess=main`` ignores anyway.
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Mapping

log = logging.getLogger(__name__)


class Notifier:
    """Sends state changes to the service manager through one notify socket.

    Args:
        address: the socket to send to: a filesystem path, ``@name`` for an abstract socket, or
            ``None`` when not running under systemd (every send is then a no-op).
        watchdog_usec: the watchdog timeout in microseconds, or ``None`` when none is expected.
        send_timeout_s: the longest a send may block (a full socket queue); the control loop
            calls :meth:`watchdog`, so a stuck manager must not stall it for long.

    Thread-safe: each send uses a socket of its own.
    """

    def __init__(self, address: str | None, *, watchdog_usec: int | None = None,
                 send_timeout_s: float = 0.1) -> None:
        self.address = address or None
        self.watchdog_usec = watchdog_usec
        self.send_timeout_s = send_timeout_s
        self._failure_logged = False

    @classmethod
    def from_environ(cls, environ: Mapping[str, str] | None = None, *,
                     pid: int | None = None) -> Notifier:
        """A notifier configured from ``$NOTIFY_SOCKET``, ``$WATCHDOG_USEC`` and ``$WATCHDOG_PID``.

        Args:
            environ: the environment to read (default ``os.environ``); tests pass their own.
            pid: this process's id, compared with ``$WATCHDOG_PID`` (default ``os.getpid()``):
                a watchdog meant for another process (our parent, say) is not ours to feed.
        """
        environ = os.environ if environ is None else environ
        pid = os.getpid() if pid is None else pid
        return cls(environ.get("NOTIFY_SOCKET") or None,
                   watchdog_usec=_watchdog_usec(environ, pid))

    @property
    def enabled(self) -> bool:
        """True when there is a socket to send to (running under systemd)."""
        return self.address is not None

    def notify(self, **fields: object) -> bool:
        """Send ``KEY=value`` lines, in the order given, as one datagram.

        A value's newlines become spaces (one line per field is the protocol). Never raises on
        a failed send: the first failure is logged at debug level, later ones silently.

        Returns:
            True if the datagram was sent; False when not under systemd, with no fields, or
            when sending failed.
        """
        if self.address is None or not fields:
            return False
        payload = "".join(f"{key}={_one_line(value)}\n" for key, value in fields.items()).encode()
        if self.address.startswith("@"):
            target = "\0" + self.address[1:]  # Linux abstract namespace
        elif self.address.startswith("/"):
            target = self.address
        else:
            self._send_failed(f"unsupported NOTIFY_SOCKET address {self.address!r}")
            return False
        try:
            with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC) as sock:
                sock.settimeout(self.send_timeout_s)
                sock.sendto(payload, target)
        except OSError as e:
            self._send_failed(f"cannot notify {self.address}: {e}")
            return False
        return True

    def ready(self) -> bool:
        """Tell systemd that start-up is complete (``READY=1``)."""
        return self.notify(READY=1)

    def status(self, text: str) -> bool:
        """Set the one-line status shown by ``systemctl status`` (``STATUS=``)."""
        return self.notify(STATUS=text)

    def watchdog(self) -> bool:
        """Keep-alive ping (``WATCHDOG=1``); send one every :meth:`watchdog_interval_s`."""
        return self.notify(WATCHDOG=1)

    def stopping(self) -> bool:
        """Tell systemd that shutdown has begun (``STOPPING=1``)."""
        return self.notify(STOPPING=1)

    def watchdog_interval_s(self) -> float | None:
        """How often to send :meth:`watchdog`, s: half the timeout (as ``sd_watchdog_enabled(3)``
        advises), or None when systemd expects no pings from this process."""
        if self.watchdog_usec is None:
            return None
        return self.watchdog_usec / 2 / 1e6

    def _send_failed(self, message: str) -> None:
        if not self._failure_logged:
            self._failure_logged = True
            log.debug("%s (further notify failures are not logged)", message)

    def __repr__(self) -> str:
        return (f"Notifier(address={self.address!r}, watchdog_usec={self.watchdog_usec!r}, "
                f"enabled={self.enabled})")


def _one_line(value: object) -> str:
    return str(value).replace("\r", " ").replace("\n", " ")


def _watchdog_usec(environ: Mapping[str, str], pid: int) -> int | None:
    """``$WATCHDOG_USEC`` if set, valid and meant for ``pid``, else None."""
    usec = environ.get("WATCHDOG_USEC")
    if not usec:
        return None
    owner = environ.get("WATCHDOG_PID")
    try:
        value = int(usec)
        if owner and int(owner) != pid:
            return None
    except ValueError:
        log.debug("ignoring malformed WATCHDOG_USEC=%r / WATCHDOG_PID=%r", usec, owner)
        return None
    return value if value > 0 else None
