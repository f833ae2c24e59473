"""The daemon's control socket: a Unix stream socket speaking line-delimited JSON.

Protocol (one request per line, one answer per line, several per connection)::

    -> {"command": "status"}
    <- {"ok": true, "command": "status", "episode": 12, "step": 40, "drop_rate": 0.0, ...}
    -> {"command": "pause"}
    <- {"ok": true, "command": "pause", "paused": true}
    -> {"command": "reset-done"}
    <- {"ok": false, "command": "reset-done", "error": "not waiting for a reset"}

Commands: :data:`COMMANDS`. The answer is the daemon's, made after it acted (a client shows it,
never its own guess). A request is at most :data:`MAX_LINE` bytes; an answer may be longer (a
client may refuse one over :data:`MAX_ANSWER`). Errors are answers too, one line each::

    <- {"ok": false, "error": "request longer than 4096 bytes"}        (then closed)
    <- {"ok": false, "error": "request nested too deeply"}
    <- {"ok": false, "error": "request not completed within 5 s"}      (then closed)
    <- {"ok": false, "error": "busy: too many connections, try again later"}   (then closed)

Clients are served side by side, each bounded (see :class:`ControlServer`): one that never
reads its answers, never ends its line or opens a thousand connections delays nobody else.

What ``robotctl view`` asks (read-only; nothing here moves the robot)::

    -> {"command": "snapshot"}
    <- {"ok": true, "command": "snapshot", ...the status fields...,
        "view": {"seq": 812, "episode": 12, "step": 40,
                 "frame": {"jpeg": "<base64>", "width": 320, "height": 240,
                           "source_size": [320, 240]},
                 "colours": {"red": "#e53935"},
                 "centroids": {"red": [163.5, 118.0]},    (full-resolution pixels, or null)
                 "state": [0.51, 0.49], "action": [0.2, -0.1], "random": false,
                 "explore_p": 0.5, "distance": 0.02,
                 "value": {"n": 21, "lo": -1.0, "hi": 1.0, "q": [...n*n, row = right wheel...],
                           "greedy": [0.1, 0.3], "wires": [[l, r, q], ...] or null}}}
    -> {"command": "episodes", "since": 0}
    <- {"ok": true, "command": "episodes", "total": 13,
        "episodes": [{"index": 0, "steps": 100, "final_distance": 0.21, ...}, ...],
        "evaluation": [...the greedy evaluation episodes run so far, the same rows]}

``view`` is the latest decision, null until there is one: ``frame`` is a camera frame the
controller sensed, at most QVGA, with the pixels the colour classifier assigned to a colour
tinted in that colour; ``centroids`` (full-resolution pixels) and ``distance`` were measured in
it, ``state`` made of it; ``action`` is what the controller then did (``random``: an
exploratory action, else the greedy one) and ``value`` is Q over an ``n x n`` grid of the
action square at that state, by the policy that chose (with its wires and greedy action).
The control thread only hands a reference over per step; the view feed's thread encodes
decisions while a client keeps asking (it stops :data:`robotctl.daemon.view_feed.WATCH_S` after the
last ask), at most once per :data:`robotctl.daemon.view_feed.MIN_PERIOD_S`: a faster client gets the
same ``seq`` again, and the first ask after a pause in asking may get ``view`` null.
``episodes`` answers at most :data:`EPISODES_PER_ANSWER` rows from index ``since``.

The socket is created with the configured mode (no access for others); the server refuses to
start over a path that is not its own socket, and :func:`request` refuses a socket that others
may write to.
"""

from __future__ import annotations

import _thread
import contextlib
import errno
import json
import logging
import math
import os
import resource
import selectors
import socket
import stat
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from robotctl.errors import ConfigError, ControlError

log = logging.getLogger(__name__)

COMMANDS = ("status", "pause", "resume", "stop", "reset-done", "snapshot", "episodes")
MAX_LINE = 4096  # bytes; a longer request is refused
MAX_ANSWER = 16 * 1024 * 1024  # bytes; request() refuses a longer answer
MAX_CLIENTS = 16  # connections served at once; one more is answered "busy" and closed
BACKLOG = 64  # connections the kernel queues before the server thread accepts them
CONNECT_RETRY_S = 0.02  # request() tries a full backlog again after this long
FD_HEADROOM = 16  # file descriptors a client may not take: the rest of the daemon needs them
REQUEST_TIMEOUT_S = 5.0  # from a request's first byte until its answer was taken
IDLE_TIMEOUT_S = 60.0  # a connection between requests
ACCEPT_BACKOFF_S = 0.1  # no accept() for this long after EMFILE
MAX_TIMEOUT_S = 3600.0  # the longest request() deadline
EPISODES_PER_ANSWER = 1000


Handler = Callable[[str, dict[str, Any]], dict[str, Any]]


class RawJSON(str):
    """A value of an answer that is JSON text already (the view feed's encoded step): sent as
    it is, so that the server thread does not encode it again."""


class _Client:
    """One connection on the server thread: what it sent but was not answered yet, what it was
    answered but did not take yet, and when it must be done by."""

    def __init__(self, sock: socket.socket, now: float) -> None:
        self.sock = sock
        self.inbox = b""  # received, not yet answered (at most MAX_LINE + one recv)
        self.outbox = bytearray()  # answered, not yet sent
        self.deadline = now + IDLE_TIMEOUT_S
        self.eof = False  # the client sent all it will send
        self.last = False  # close once the outbox is sent (refused line, timeout)

    @property
    def busy(self) -> bool:
        """In the middle of a request: a partial line, or an answer not taken."""
        return bool(self.inbox or self.outbox)


class ControlServer:
    """Serves :data:`COMMANDS` on ``path`` from a background thread, to many clients at once.

    Bounds (a client that misbehaves costs others nothing):

    * at most :data:`MAX_CLIENTS` connections at a time, and none that would leave fewer than
      :data:`FD_HEADROOM` file descriptors below the process's limit (the run store,
      checkpoints and camera need theirs): a newcomer closes the connection idle the longest,
      or, when every one is in the middle of a request, is answered with a one-line ``busy``
      error and closed; ``EMFILE`` (or ``ENFILE``) from ``accept()`` stops accepting for
      :data:`ACCEPT_BACKOFF_S`, then it tries again;
    * a request line of at most :data:`MAX_LINE` bytes (a longer one, or one nested too deeply
      to parse, gets a one-line error);
    * :data:`REQUEST_TIMEOUT_S` from a request's first byte until its answer was taken (a client
      that never ends its line, or never reads, is closed), :data:`IDLE_TIMEOUT_S` between
      requests;
    * nothing blocks the thread but ``select``: answers are sent as the client takes them.

    If the thread fails all the same, the failure is logged and ``on_failure(error)`` is called
    (default: interrupt the main thread, as Ctrl-C would): the robot is stopped, never left
    driving with nobody able to stop it.

    Args:
        path: socket path (its folder must exist).
        mode: permission bits, e.g. 0o660.
        handle: ``handle(command, request) -> answer fields`` (``request``: the whole JSON
            object); runs on the server thread, must be quick and must only read or set
            thread-safe state.
        on_failure: called on the server thread if it dies (see above).
    """

    def __init__(self, path: Path, *, mode: int, handle: Handler,
                 on_failure: Callable[[BaseException], None] | None = None) -> None:
        self.path, self.mode, self.handle = Path(path), mode, handle
        self.on_failure = on_failure
        self.failure: BaseException | None = None
        soft, _ = resource.getrlimit(resource.RLIMIT_NOFILE)
        self._fd_limit = soft if soft != resource.RLIM_INFINITY else 1 << 20
        self._prepare_path()
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            self._sock.bind(str(self.path))
            os.chmod(self.path, mode)
            st = os.stat(self.path)
            if stat.S_IMODE(st.st_mode) != mode or st.st_uid != os.geteuid():
                raise ControlError(
                    f"{self.path}: socket has mode {stat.S_IMODE(st.st_mode):o} owner "
                    f"{st.st_uid}, expected mode {mode:o} owner {os.geteuid()}; refusing it")
            self._sock.listen(BACKLOG)
            self._sock.setblocking(False)
        except OSError as e:
            self._sock.close()
            raise ControlError(f"{self.path}: cannot serve the control socket: {e}") from e
        except BaseException:
            self._sock.close()
            raise
        self._stopping = threading.Event()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._clients: dict[socket.socket, _Client] = {}
        self._sel = selectors.DefaultSelector()
        self._accept_again: float | None = None  # backing off after EMFILE until then
        self._warned = 0.0  # time.monotonic() of the last warning about refused clients
        self._thread = threading.Thread(target=self._serve, name="control", daemon=True)
        self._thread.start()

    def _prepare_path(self) -> None:
        if not self.path.parent.is_dir():
            raise ConfigError(f"{self.path}: folder {self.path.parent} does not exist")
        try:
            st = os.lstat(self.path)
        except FileNotFoundError:
            return
        if not stat.S_ISSOCK(st.st_mode) or st.st_uid != os.geteuid():
            raise ControlError(f"{self.path}: exists and is not this user's socket; refusing "
                               "to replace it")
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            probe.connect(str(self.path))
        except OSError:  # a stale socket of a process that died: ours to replace
            self.path.unlink()
        else:
            raise ControlError(f"{self.path}: another robotctl daemon is serving it")
        finally:
            probe.close()

    @property
    def alive(self) -> bool:
        """The server thread is serving."""
        return self._thread.is_alive()

    def close(self) -> None:
        """Stop serving and remove the socket; idempotent, quick whatever clients do."""
        if self._stopping.is_set():
            return
        self._stopping.set()
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")
        self._thread.join(2.0)
        if self._thread.is_alive():
            log.warning("control socket %s: the server thread did not stop within 2 s",
                        self.path)
        for s in (self._sock, self._wake_r, self._wake_w):
            s.close()
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()

    def __enter__(self) -> ControlServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the server thread ----------------------------------------------------------------------
    def _serve(self) -> None:
        try:
            self._loop()
        except BaseException as e:
            if self._stopping.is_set():  # closed under it: not a failure
                return
            self.failure = e
            log.critical("control socket %s: the server thread failed: %r", self.path, e,
                         exc_info=True)
            if self.on_failure is not None:
                self.on_failure(e)
            else:
                _thread.interrupt_main()
        finally:
            for client in list(self._clients.values()):
                client.sock.close()
            self._clients.clear()
            self._sel.close()

    def _loop(self) -> None:
        sel = self._sel
        sel.register(self._sock, selectors.EVENT_READ)
        sel.register(self._wake_r, selectors.EVENT_READ)
        while not self._stopping.is_set():
            now = time.monotonic()
            if self._accept_again is not None and now >= self._accept_again:
                sel.register(self._sock, selectors.EVENT_READ)
                self._accept_again = None
            due = [c.deadline for c in self._clients.values()]
            if self._accept_again is not None:
                due.append(self._accept_again)
            timeout = min([now + 1.0, *due]) - now
            for key, events in sel.select(max(0.0, timeout)):
                if key.fileobj is self._wake_r:
                    with contextlib.suppress(OSError):
                        self._wake_r.recv(64)
                elif key.fileobj is self._sock:
                    self._accept()
                else:
                    self._serve_client(self._clients[key.fileobj], events)
            now = time.monotonic()
            for client in [c for c in self._clients.values() if now >= c.deadline]:
                self._expire(client)

    def _accept(self) -> None:
        for _ in range(MAX_CLIENTS):  # a burst at a time; the rest on the next select
            try:
                sock, _ = self._sock.accept()
            except (BlockingIOError, InterruptedError):
                return
            except ConnectionAbortedError:
                continue
            except OSError as e:
                if e.errno not in (errno.EMFILE, errno.ENFILE, errno.ENOBUFS, errno.ENOMEM):
                    raise
                self._warn(f"cannot accept a client ({os.strerror(e.errno)}); pausing "
                           f"{ACCEPT_BACKOFF_S:g} s")
                self._sel.unregister(self._sock)
                self._accept_again = time.monotonic() + ACCEPT_BACKOFF_S
                return
            sock.setblocking(False)
            idle = [c for c in self._clients.values() if not c.busy]
            full = len(self._clients) >= MAX_CLIENTS
            if sock.fileno() >= self._fd_limit - FD_HEADROOM or (full and not idle):
                with contextlib.suppress(OSError):
                    sock.send(_encode({"ok": False, "error": "busy: too many connections, try "
                                       "again later"}))
                sock.close()
                self._warn("refused a client as busy (too many connections)")
                continue
            if full:  # the newcomer has something to say; the longest idle has not
                self._drop(min(idle, key=lambda c: c.deadline))
            self._clients[sock] = _Client(sock, time.monotonic())
            self._sel.register(sock, selectors.EVENT_READ)

    def _warn(self, message: str) -> None:
        """Log ``message`` at most once every 10 s (a flood of clients must not flood the log)."""
        now = time.monotonic()
        if now - self._warned >= 10.0:
            self._warned = now
            log.warning("control socket %s: %s", self.path, message)

    def _serve_client(self, client: _Client, events: int) -> None:
        try:
            if events & selectors.EVENT_READ:
                self._receive(client)
            self._work(client)
        except Exception:  # a bug in answering one client must not end the server for all
            log.exception("control socket %s: dropping a client", self.path)
            self._drop(client)

    def _receive(self, client: _Client) -> None:
        try:
            data = client.sock.recv(MAX_LINE)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._drop(client)
            return
        if not data:
            client.eof = True
        elif not client.busy:
            client.deadline = time.monotonic() + REQUEST_TIMEOUT_S
        client.inbox += data

    def _work(self, client: _Client) -> None:
        """Send what the client was answered; then answer one complete line of its, at most,
        so that a client with many requests queued waits its turn behind the others."""
        if client.sock not in self._clients:
            return
        answered = False
        while True:
            if client.outbox:
                try:
                    sent = client.sock.send(client.outbox)
                except (BlockingIOError, InterruptedError):
                    sent = 0
                except OSError:
                    self._drop(client)
                    return
                del client.outbox[:sent]
                if client.outbox:
                    break
                client.deadline = time.monotonic() + (
                    REQUEST_TIMEOUT_S if client.inbox else IDLE_TIMEOUT_S)
            if client.last:
                self._drop(client)
                return
            if b"\n" in client.inbox:
                if answered:
                    break
                line, client.inbox = client.inbox.split(b"\n", 1)
                client.outbox += self._answer(line)
                answered = True
            elif len(client.inbox) > MAX_LINE:
                client.outbox += _encode({"ok": False,
                                          "error": f"request longer than {MAX_LINE} bytes"})
                client.last = True
            elif client.eof:
                self._drop(client)
                return
            else:
                break
        # read the next request only once every answer was taken and every line answered
        # (a writable client with a line left comes back on the next round at once)
        waiting = client.outbox or b"\n" in client.inbox
        self._sel.modify(client.sock, selectors.EVENT_WRITE if waiting else selectors.EVENT_READ)

    def _expire(self, client: _Client) -> None:
        if client.inbox and not client.outbox:  # a line never finished: say why it is closed
            with contextlib.suppress(OSError):
                client.sock.send(_encode({"ok": False, "error": "request not completed within "
                                          f"{REQUEST_TIMEOUT_S:g} s"}))
        self._drop(client)

    def _drop(self, client: _Client) -> None:
        if self._clients.pop(client.sock, None) is not None:
            self._sel.unregister(client.sock)
            client.sock.close()

    def _answer(self, line: bytes) -> bytes:
        try:
            request = json.loads(line)
            command = request["command"] if isinstance(request, dict) else None
        except RecursionError:
            return _encode({"ok": False, "error": "request nested too deeply"})
        except (ValueError, KeyError, TypeError):
            command, request = None, None
        if not isinstance(command, str) or command not in COMMANDS:
            return _encode({"ok": False, "error": "expected a JSON line like "
                            f'{{"command": "status"}}, commands: {", ".join(COMMANDS)}'})
        try:
            return _encode({"ok": True, "command": command, **self.handle(command, request)})
        except Exception as e:  # a bug in the handler must not kill the server thread
            log.exception("control command %s failed", command)
            return _encode({"ok": False, "command": command, "error": str(e)})


def _encode(answer: dict) -> bytes:
    """One answer line; values that are :class:`RawJSON` are spliced in as they are."""
    raw = {k: v for k, v in answer.items() if isinstance(v, RawJSON)}
    text = json.dumps({k: v for k, v in answer.items() if k not in raw}, allow_nan=False,
                      default=str)
    if raw:  # splice JSON text in before the closing brace
        text = text[:-1] + "".join(f", {json.dumps(k)}: {v}" for k, v in raw.items()) + "}"
    return (text + "\n").encode()


def check_socket(path: Path) -> None:
    """Raise ControlError unless ``path`` is a socket that others may not write to."""
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise ControlError(f"{path}: no control socket (is robotctl run running?)") from None
    except OSError as e:
        raise ControlError(f"{path}: {e.strerror or e}") from e
    if not stat.S_ISSOCK(st.st_mode):
        raise ControlError(f"{path}: not a socket")
    if st.st_mode & 0o002:
        raise ControlError(f"{path}: the socket is writable by everyone (mode "
                           f"{stat.S_IMODE(st.st_mode):o}); refusing to talk to it")


def encode_request(command: str, **fields: Any) -> bytes:
    """One request line; ConfigError for an unknown command or a line over :data:`MAX_LINE`."""
    if command not in COMMANDS:
        raise ConfigError(f"unknown command {command!r}, expected one of {', '.join(COMMANDS)}")
    line = (json.dumps({"command": command, **fields}) + "\n").encode()
    if len(line) > MAX_LINE:
        raise ConfigError(f"request {command!r} is longer than {MAX_LINE} bytes")
    return line


def _connect(s: socket.socket, path: Path, deadline: float) -> None:
    """Connect before ``deadline``; a full backlog (a flood of other clients) is tried again."""
    while True:
        s.settimeout(max(1e-3, deadline - time.monotonic()))
        try:
            s.connect(str(path))
            return
        except BlockingIOError:  # EAGAIN: the daemon's backlog is full for now
            if time.monotonic() + CONNECT_RETRY_S >= deadline:
                raise TimeoutError from None
            time.sleep(CONNECT_RETRY_S)


def request(path: Path, command: str, *, timeout_s: float = 5.0, **fields: Any) -> dict[str, Any]:
    """Send ``command`` (with ``fields``, e.g. ``since=10``) to the daemon at ``path`` and
    return its answer.

    Args:
        timeout_s: the whole exchange's deadline, s, in (0, :data:`MAX_TIMEOUT_S`]: connecting,
            sending and reading the answer together.

    Raises ConfigError for a bad ``timeout_s``; ControlError when the socket is missing,
    refused, writable by others, silent past the deadline, or its answer is longer than
    :data:`MAX_ANSWER` bytes or not a JSON object.
    """
    path = Path(path)
    if not (isinstance(timeout_s, int | float) and math.isfinite(timeout_s)
            and 0 < timeout_s <= MAX_TIMEOUT_S):
        raise ConfigError(f"timeout: expected seconds > 0 and <= {MAX_TIMEOUT_S:g}, got "
                          f"{timeout_s!r}")
    line = encode_request(command, **fields)
    check_socket(path)
    deadline = time.monotonic() + timeout_s
    data = bytearray()
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        try:
            _connect(s, path, deadline)
            s.settimeout(max(1e-3, deadline - time.monotonic()))
            s.sendall(line)
            while b"\n" not in data:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError
                s.settimeout(left)
                chunk = s.recv(65536)
                if not chunk:
                    break
                data += chunk
                if len(data) > MAX_ANSWER:
                    raise ControlError(f"{path}: the answer to {command!r} is longer than "
                                       f"{MAX_ANSWER} bytes; refusing it")
        except TimeoutError:
            raise ControlError(f"{path}: no answer to {command!r} within {timeout_s:g} s") from None
        except OSError as e:
            raise ControlError(f"{path}: {e.strerror or e}") from e
    answer_line = bytes(data).split(b"\n", 1)[0]
    try:
        answer = json.loads(answer_line)
    except (ValueError, RecursionError):
        answer = None
    if not isinstance(answer, dict):
        raise ControlError(f"{path}: the answer is not a JSON object: {answer_line[:200]!r}")
    return answer
