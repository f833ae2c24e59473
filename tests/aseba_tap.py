"""A headless asebaplayground and a tap in front of it: the robot side of the direct Thymio links.

The playground's TCP port takes one client, so tests put a :class:`Tap` between the driver and
the robot. The tap holds one connection to the playground for its whole life and offers the
driver either a **pseudo-terminal** (``tap.serial_url()``: a real pty, whose other end the tap
bridges to the playground's TCP port, as a USB Thymio's serial port would be) or a **TCP port**
(``tap.tcp_url()``, one client at a time). It forwards every byte unchanged and, from outside
the driver under test, watches the robot: it reads the motor targets with its own GET_VARIABLES
(:meth:`motors`), counts the wheel events the driver sent (:meth:`events`), and injects faults
towards the driver: line noise, lost replies, a cut link. It parses frames with its own few
lines, independent of drivers.aseba.

A driver that connects straight to the playground (``playground.url()``) is the other case.
"""

from __future__ import annotations

import os
import select
import signal
import socket
import struct
import threading
import time
import tty
from pathlib import Path
from typing import Any

from tests.aseba_stack import AsebaStack, _tcp_states, require_components

HEADER = struct.Struct("<HHH")
DEAD_S = 3.0
"""The direct links' ``dead_s`` in these tests unless one asks for another: a playground on a
loaded CI machine (two stages, one emulated) can stall past the driver's default 0.8 s, which
only the test of that very timing (and its margin) is about."""


class Playground:
    """A headless asebaplayground serving one Thymio II on a free TCP port."""

    def __init__(self, root: Path, **world: Any) -> None:
        require_components("asebaplayground")
        self._stack = AsebaStack(root, **world)
        self.port = self._stack.node_port
        self._stack.start_playground()

    def url(self, **options: object) -> str:
        query = "&".join(f"{k}={v}" for k, v in {"dead_s": DEAD_S, **options}.items())
        return f"thymio+tcp://127.0.0.1:{self.port}?{query}"

    def kill(self) -> float:
        """SIGKILL the playground; the monotonic time of the kill."""
        return self._stack.kill_playground()

    def pause(self, paused: bool) -> None:
        proc = self._stack._playground
        os.kill(proc.pid, signal.SIGSTOP if paused else signal.SIGCONT)

    def restart(self) -> None:
        self._stack.start_playground()

    def wait_no_client(self, timeout_s: float = 20.0) -> None:
        """Until the playground has closed its side of every connection (a new client before
        that can crash it)."""
        deadline = time.monotonic() + timeout_s
        while {"01", "08", "09"} & set(_tcp_states(self.port)):
            if time.monotonic() > deadline:
                raise TimeoutError("the playground kept a client connection")
            time.sleep(0.02)

    def close(self) -> None:
        self._stack.close()


def _frames(buf: bytearray) -> list[bytes]:
    out = []
    while len(buf) >= 6:
        n = HEADER.unpack_from(buf)[0]
        if len(buf) < 6 + n:
            break
        out.append(bytes(buf[: 6 + n]))
        del buf[: 6 + n]
    return out


class Tap:
    """Bridge a driver (pty or TCP) to the playground; watch and spoil; see the module doc."""

    def __init__(self, playground: Playground, *, mode: str = "pty",
                 hang_up_with_playground: bool = True) -> None:
        self.mode = mode
        self.hang_up_with_playground = hang_up_with_playground
        playground.wait_no_client()
        self._up = socket.create_connection(("127.0.0.1", playground.port), timeout=5)
        self._up.settimeout(None)
        self._up.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._lock = threading.Condition()
        self._user_events: list[tuple[float, tuple[int, ...]]] = []
        self._replies: dict[tuple[int, int], tuple[int, ...]] = {}
        self._asking: set[tuple[int, int]] = set()
        self._noise: list[bytes] = []
        self._outbox: list[bytes] = []
        self._drop = 0
        self._down_buf = bytearray()  # from the driver, until whole frames
        self._up_buf = bytearray()  # from the node
        self.cut_done = threading.Event()
        self._cut = threading.Event()
        self.upstream_lost = threading.Event()
        self._stopping = threading.Event()
        self._client: socket.socket | None = None
        self._master = self._slave = -1
        if mode == "pty":
            self._master, self._slave = os.openpty()
            tty.setraw(self._slave)
            self.path = os.ttyname(self._slave)
        else:
            self._listen = socket.create_server(("127.0.0.1", 0))
            self.port = self._listen.getsockname()[1]
        self._thread = threading.Thread(target=self._serve, name="aseba-tap", daemon=True)
        self._thread.start()
        self.addresses = self._describe()

    # -- urls --------------------------------------------------------------------------------------
    def url(self, **options: object) -> str:
        query = "&".join(f"{k}={v}" for k, v in {"dead_s": DEAD_S, **options}.items())
        base = (f"thymio+serial://{self.path}" if self.mode == "pty"
                else f"thymio+tcp://127.0.0.1:{self.port}")
        return f"{base}?{query}"

    @property
    def where(self) -> str:
        return self.path if self.mode == "pty" else f"127.0.0.1:{self.port}"

    # -- watching the robot ------------------------------------------------------------------------
    def get(self, name: str, length: int = 1, timeout_s: float = 3.0) -> tuple[int, ...]:
        """Read ``name`` (``length`` words) from the robot with the tap's own GET_VARIABLES."""
        key = (self.addresses[name], length)
        deadline = time.monotonic() + timeout_s
        with self._lock:
            self._asking.add(key)
            self._replies.pop(key, None)
        while True:
            with self._lock:  # sent by the bridge thread once it has passed on what the
                self._outbox.append(  # driver wrote before this call
                    HEADER.pack(6, 0, 0xA00B) + struct.pack("<3H", 1, *key))
            with self._lock:
                self._lock.wait_for(lambda: key in self._replies, 0.3)
                if key in self._replies:
                    self._asking.discard(key)
                    return self._replies.pop(key)
            if time.monotonic() > deadline:
                raise TimeoutError(f"tap: no reply to its GET_VARIABLES of {name}")

    def motors(self, max_speed: int = 500) -> tuple[float, float]:
        left, right = self.get("motor.left.target", 2)
        return left / max_speed, right / max_speed

    def events(self) -> list[tuple[float, tuple[int, ...]]]:
        """The user events the driver sent so far: (monotonic time, i16 args)."""
        with self._lock:
            return list(self._user_events)

    # -- spoiling --------------------------------------------------------------------------------
    def noise(self, data: bytes) -> None:
        """Insert ``data`` into the stream towards the driver (before the next frame)."""
        with self._lock:
            self._noise.append(data)

    def drop_replies(self, count: int) -> None:
        """Lose the next ``count`` VARIABLES replies on their way to the driver."""
        with self._lock:
            self._drop += count

    def dropping(self) -> int:
        """How many replies are still to be lost (0: the last loss has happened)."""
        with self._lock:
            return self._drop

    def cut(self) -> float:
        """Pull the cable: close the driver's side now (the tap still watches the robot);
        the monotonic time of the cut."""
        self._cut.set()
        if not self.cut_done.wait(5):
            raise TimeoutError("tap: the cut did not happen")
        return time.monotonic()

    def close(self) -> None:
        self._stopping.set()
        self._thread.join(5)
        self._up.close()

    # -- the bridge ------------------------------------------------------------------------------
    def _describe(self) -> dict[str, int]:
        """Named variable -> address, from the node's own description (read by the tap)."""
        self._described: list[tuple[str, int]] = []
        self._to_node(HEADER.pack(4, 0, 0xA010) + struct.pack("<2H", 1, 5))
        deadline = time.monotonic() + 5
        with self._lock:
            self._lock.wait_for(lambda: len(self._described) >= 30, 5)
        if time.monotonic() > deadline or not self._described:
            raise TimeoutError("tap: no description from the playground")
        time.sleep(0.1)
        out, address = {}, 0
        for name, size in self._described:
            out[name] = address
            address += size
        return out

    def _to_node(self, data: bytes) -> None:
        with self._lock:  # whole frames only: the driver's and the tap's never interleave
            self._up.sendall(data)

    def _to_driver(self, data: bytes) -> None:
        if self.cut_done.is_set():
            return
        try:
            if self.mode == "pty":
                os.write(self._master, data)
            elif self._client is not None:
                self._client.sendall(data)
        except OSError:
            pass  # the driver side is gone: its loss, the robot goes on

    def _from_node(self, frame: bytes) -> None:
        n, _, type_ = HEADER.unpack_from(frame)
        if type_ == 0x9001 and not hasattr(self, "addresses"):
            size, length = struct.unpack_from("<HB", frame, 6)
            with self._lock:
                self._described.append((frame[9 : 9 + length].decode(), size))
                self._lock.notify_all()
        if type_ == 0x9005:
            words = struct.unpack_from(f"<{n // 2}h", frame, 6)
            key = (words[0], len(words) - 1)
            with self._lock:
                if key in self._asking and key not in self._replies:
                    self._replies[key] = words[1:]
                    self._lock.notify_all()
                    return  # the tap's own reply
                if self._drop > 0:
                    self._drop -= 1
                    return
        with self._lock:
            noise, self._noise = b"".join(self._noise), []
        self._to_driver(noise + frame)

    def _from_driver(self, data: bytes) -> None:
        self._down_buf += data
        for frame in _frames(self._down_buf):
            n, _, type_ = HEADER.unpack_from(frame)
            if type_ < 0x8000:
                args = struct.unpack_from(f"<{n // 2}h", frame, 6)
                with self._lock:
                    self._user_events.append((time.monotonic(), args))
                    self._lock.notify_all()
            self._to_node(frame)

    def _serve(self) -> None:
        try:
            while not self._stopping.is_set():
                if self._cut.is_set() and not self.cut_done.is_set():
                    self._close_down()
                fds: list[Any] = [self._up]
                if self.cut_done.is_set():
                    pass
                elif self.mode == "pty":
                    fds.append(self._master)
                else:
                    fds.append(self._client if self._client is not None else self._listen)
                ready = select.select(fds, [], [], 0.005)[0]
                with self._lock:
                    outbox, self._outbox = self._outbox, []
                if outbox:  # what the driver wrote before: passed on first
                    ready = list(set(ready) | set(select.select(fds[1:], [], [], 0)[0]))
                for fd in ready:
                    if fd is self._up:
                        data = self._up.recv(65536)
                        if not data:
                            self.upstream_lost.set()
                            if self.hang_up_with_playground:
                                return
                            self._stopping.wait()
                            return
                        self._up_buf += data
                        for frame in _frames(self._up_buf):
                            self._from_node(frame)
                    elif self.mode == "tcp" and fd is self._listen:
                        self._client, _ = self._listen.accept()
                        self._down_buf.clear()
                    elif self.mode == "tcp":
                        data = self._client.recv(65536)
                        if not data:  # the driver went away: half a frame is never passed on
                            self._client.close()
                            self._client = None
                            self._down_buf.clear()
                        else:
                            self._from_driver(data)
                    else:
                        try:
                            data = os.read(self._master, 65536)
                        except OSError:
                            data = b""
                        self._from_driver(data)
                for frame in outbox:
                    self._to_node(frame)
        finally:
            self._close_down()

    def _close_down(self) -> None:
        if self.cut_done.is_set():
            return
        if self.mode == "pty":
            os.close(self._master)
            os.close(self._slave)
        else:
            if self._client is not None:
                self._client.close()
            self._listen.close()
        self.cut_done.set()
