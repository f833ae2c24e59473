"""The daemon's control socket: a Unix stream socket speaking line-delimited JSON.

Protocol (one request per line, one answer per line, several per connection)::

    -> {"command": "status"}
    <- {"ok": true, "command": "status", "episode": 12, "step": 40, "drop_rate": 0.0, ...}
    -> {"command": "pause"}
    <- {"ok": true, "command": "pause", "paused": true}
    -> {"command": "reset-done"}
    <- {"ok": false, "command": "reset-done", "error": "not waiting for a reset"}

Commands: :data:`COMMANDS`. The answer is the daemon's, made after it acted (a client shows it,
never its own guess). A request is at most :data:`MAX_LINE` bytes; an answer may be longer.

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

import contextlib
import json
import logging
import os
import selectors
import socket
import stat
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from robotctl.errors import ConfigError, ControlError

log = logging.getLogger(__name__)

COMMANDS = ("status", "pause", "resume", "stop", "reset-done", "snapshot", "episodes")
MAX_LINE = 4096  # bytes; a longer request is refused
EPISODES_PER_ANSWER = 1000


Handler = Callable[[str, dict[str, Any]], dict[str, Any]]


class RawJSON(str):
    """A value of an answer that is JSON text already (the view feed's encoded step): sent as
    it is, so that the server thread does not encode it again."""


class ControlServer:
    """Serves :data:`COMMANDS` on ``path`` from a background thread.

    Args:
        path: socket path (its folder must exist).
        mode: permission bits, e.g. 0o660.
        handle: ``handle(command, request) -> answer fields`` (``request``: the whole JSON
            object); runs on the server thread and must only read or set thread-safe state.
    """

    def __init__(self, path: Path, *, mode: int, handle: Handler) -> None:
        self.path, self.mode, self.handle = Path(path), mode, handle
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
            self._sock.listen(4)
            self._sock.setblocking(False)
        except OSError as e:
            self._sock.close()
            raise ControlError(f"{self.path}: cannot serve the control socket: {e}") from e
        except BaseException:
            self._sock.close()
            raise
        self._stopping = threading.Event()
        self._wake_r, self._wake_w = socket.socketpair()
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

    def close(self) -> None:
        """Stop serving and remove the socket; idempotent."""
        if self._stopping.is_set():
            return
        self._stopping.set()
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")
        self._thread.join(5.0)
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
        sel = selectors.DefaultSelector()
        sel.register(self._sock, selectors.EVENT_READ, None)
        sel.register(self._wake_r, selectors.EVENT_READ, None)
        buffers: dict[socket.socket, bytes] = {}
        try:
            while not self._stopping.is_set():
                for key, _ in sel.select(timeout=1.0):
                    conn = key.fileobj
                    if conn is self._wake_r:
                        continue
                    if conn is self._sock:
                        with contextlib.suppress(BlockingIOError):
                            client, _ = self._sock.accept()
                            client.setblocking(False)
                            sel.register(client, selectors.EVENT_READ, None)
                            buffers[client] = b""
                        continue
                    if not self._read(conn, buffers):
                        sel.unregister(conn)
                        buffers.pop(conn, None)
                        conn.close()
        finally:
            for conn in buffers:
                conn.close()
            sel.close()

    def _read(self, conn: socket.socket, buffers: dict[socket.socket, bytes]) -> bool:
        try:
            data = conn.recv(MAX_LINE)
        except (BlockingIOError, InterruptedError):
            return True
        except OSError:
            return False
        if not data:
            return False
        buffers[conn] += data
        while b"\n" in buffers[conn]:
            line, buffers[conn] = buffers[conn].split(b"\n", 1)
            self._answer(conn, line)
        if len(buffers[conn]) > MAX_LINE:
            self._send(conn, {"ok": False, "error": f"request longer than {MAX_LINE} bytes"})
            return False
        return True

    def _answer(self, conn: socket.socket, line: bytes) -> None:
        try:
            request = json.loads(line)
            command = request["command"] if isinstance(request, dict) else None
        except (ValueError, KeyError, TypeError):
            command, request = None, None
        if command not in COMMANDS:
            self._send(conn, {"ok": False, "error": "expected a JSON line like "
                              f'{{"command": "status"}}, commands: {", ".join(COMMANDS)}'})
            return
        try:
            answer = {"ok": True, "command": command, **self.handle(command, request)}
        except Exception as e:  # a bug in the handler must not kill the server thread
            log.exception("control command %s failed", command)
            answer = {"ok": False, "command": command, "error": str(e)}
        self._send(conn, answer)

    @staticmethod
    def _send(conn: socket.socket, answer: dict) -> None:
        raw = {k: v for k, v in answer.items() if isinstance(v, RawJSON)}
        text = json.dumps({k: v for k, v in answer.items() if k not in raw}, allow_nan=False,
                          default=str)
        if raw:  # splice JSON text in before the closing brace
            text = text[:-1] + "".join(f", {json.dumps(k)}: {v}" for k, v in raw.items()) + "}"
        data = (text + "\n").encode()
        with contextlib.suppress(OSError):
            conn.setblocking(True)
            conn.settimeout(1.0)
            conn.sendall(data)
            conn.setblocking(False)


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


def request(path: Path, command: str, *, timeout_s: float = 5.0, **fields: Any) -> dict[str, Any]:
    """Send ``command`` (with ``fields``, e.g. ``since=10``) to the daemon at ``path`` and
    return its answer.

    Raises ControlError when the socket is missing, refused, writable by others, or silent.
    """
    path = Path(path)
    line = encode_request(command, **fields)
    check_socket(path)
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.settimeout(timeout_s)
        try:
            s.connect(str(path))
            s.sendall(line)
            data = b""
            while not data.endswith(b"\n"):
                chunk = s.recv(65536)
                if not chunk:
                    break
                data += chunk
        except TimeoutError:
            raise ControlError(f"{path}: no answer to {command!r} within {timeout_s:g} s") from None
        except OSError as e:
            raise ControlError(f"{path}: {e.strerror or e}") from e
    try:
        return json.loads(data)
    except ValueError:
        raise ControlError(f"{path}: answer is not JSON: {data[:200]!r}") from None
