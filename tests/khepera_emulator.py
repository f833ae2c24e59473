"""A Khepera II emulator on a real pseudo-terminal, with fault injection, for the driver tests.

The emulator serves the master side of ``os.openpty()`` from a thread; a driver opens the slave
path like a serial device::

    with KheperaEmulator(proximity=(100,) * 8) as emu:
        with open_driver(emu.url(baud=38400)) as driver:
            driver.set_wheels(0.5, 0.5)
        assert emu.lines()[-1] == "D,0,0"

State: wheel speeds (motor units, pulses per 10 ms, as commanded: ideal motors), encoder positions
that integrate the speeds over wall-clock time, settable proximity and ambient values. Every command
line is recorded with its arrival time (``records``), every reply in ``sent``. Faults queued
with :meth:`inject` replace the replies to the next matching commands; the command itself is
still recorded and obeyed.
"""

from __future__ import annotations

import os
import re
import select
import termios
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass
from typing import Self

FAULTS = ("garbage", "wrong-letter", "short", "out-of-range", "partial", "silent", "slow", "hangup")
_BAUDS = {getattr(termios, f"B{b}"): b for b in (9600, 19200, 38400, 57600, 115200, 230400)}
_LINE_END = re.compile(rb"[\r\n]")


@dataclass(frozen=True)
class Record:
    """One command the emulator received: ``line`` without its terminator, ``time_s`` monotonic."""

    time_s: float
    line: str

    @property
    def letter(self) -> str:
        return self.line[:1]


@dataclass(frozen=True)
class Fault:
    """A reply fault for the next ``times`` commands whose letter is ``letter`` (None: any).

    kinds: ``garbage`` (``payload`` instead of the reply), ``wrong-letter``, ``short`` (one value
    missing, or an extra one on a reply without values), ``out-of-range`` (every value 4096, past
    the 10 bits of N and O), ``partial`` (half the reply, no line end),
    ``silent`` (no reply), ``slow`` (the reply after ``delay_s``), ``hangup`` (close the master).
    """

    kind: str
    letter: str | None = None
    times: int = 1
    delay_s: float = 1.0
    payload: bytes = b"\x8f#!\x00q,,7\r\n"

    def __post_init__(self) -> None:
        if self.kind not in FAULTS:
            raise ValueError(f"unknown fault {self.kind!r}, expected one of {FAULTS}")


class KheperaEmulator:
    """A Khepera II on a pty. ``pace=True`` delays replies by their wire time at the line's baud."""

    def __init__(
        self, *, proximity: tuple[int, ...] = (0,) * 8, ambient: tuple[int, ...] = (500,) * 8,
        pace: bool = False,
    ) -> None:
        self.proximity, self.ambient, self.pace = tuple(proximity), tuple(ambient), pace
        self.speeds = (0, 0)
        self._positions = [0.0, 0.0]
        self._t = time.monotonic()
        self._records: list[Record] = []
        self._sent: list[bytes] = []
        self._faults: list[list] = []  # [Fault, remaining times]
        self._changed = threading.Condition()  # an RLock inside: predicates may call lines()
        self._stopping = threading.Event()
        self._hangup = threading.Event()
        self.hung_up = threading.Event()  # set once the master is closed (hang-up or close())
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.path = os.ttyname(self._slave)
        self._thread = threading.Thread(target=self._serve, name="khepera-emulator", daemon=True)
        self._thread.start()

    # -- what a test uses ------------------------------------------------------------------------
    def url(self, **params: object) -> str:
        query = "&".join(f"{k}={v}" for k, v in params.items())
        return f"khepera+serial://{self.path}" + (f"?{query}" if query else "")

    @property
    def records(self) -> list[Record]:
        with self._changed:
            return list(self._records)

    def lines(self, letter: str | None = None) -> list[str]:
        """The command lines received so far, optionally only those starting with ``letter``."""
        return [r.line for r in self.records if letter is None or r.letter == letter]

    def positions(self) -> tuple[float, float]:
        """Encoder positions now, pulses (fractional)."""
        with self._changed:
            self._advance(time.monotonic())
            return (self._positions[0], self._positions[1])

    def inject(self, fault: Fault) -> None:
        with self._changed:
            self._faults.append([fault, fault.times])

    @property
    def sent(self) -> list[bytes]:
        """Everything written back to the driver so far, one entry per reply (or fault)."""
        with self._changed:
            return list(self._sent)

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float = 10.0) -> None:
        """Wait until ``predicate()`` holds (checked on every command and reply).

        Raises TimeoutError after ``timeout_s``.
        """
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while not predicate():
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise TimeoutError(f"emulator: condition not met in {timeout_s} s; "
                                       f"received {self.lines()}")
                self._changed.wait(remaining)

    def baud(self) -> int:
        """The baud rate the line is configured for (whoever opened it last set it)."""
        return _BAUDS[termios.tcgetattr(self._slave)[5]]

    def hang_up(self, timeout_s: float = 5.0) -> None:
        """Close the master side now, as if the cable were pulled."""
        self._hangup.set()
        if not self.hung_up.wait(timeout_s):
            raise TimeoutError("emulator did not hang up")

    def close(self) -> None:
        self._stopping.set()
        self._thread.join(5.0)
        if self._thread.is_alive():
            raise RuntimeError("emulator thread did not stop")
        self._close_fds()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the robot -------------------------------------------------------------------------------
    def _advance(self, now: float) -> None:
        steps = (now - self._t) / 0.01  # speeds are pulses per 10 ms
        self._positions = [p + s * steps for p, s in zip(self._positions, self.speeds, strict=True)]
        self._t = now

    def _answer(self, line: str) -> str:
        letter, *args = line.split(",")
        try:
            values = [int(a) for a in args]
        except ValueError:
            return "z,Protocol error"
        if letter == "D" and len(values) == 2:
            self._advance(time.monotonic())
            self.speeds = (values[0], values[1])
            return "d"
        if letter == "G" and len(values) == 2:
            self._advance(time.monotonic())
            self._positions = [float(values[0]), float(values[1])]
            return "g"
        if args:
            return "z,Protocol error"
        if letter == "E":
            return f"e,{self.speeds[0]},{self.speeds[1]}"
        if letter == "H":
            self._advance(time.monotonic())
            return "h," + ",".join(str(int(p)) for p in self._positions)
        if letter in ("N", "O"):
            values = self.proximity if letter == "N" else self.ambient
            return letter.lower() + "," + ",".join(str(v) for v in values)
        return "z,Protocol error"

    def _take_fault(self, letter: str) -> Fault | None:
        for entry in self._faults:
            fault, _ = entry
            if fault.letter is None or fault.letter == letter:
                entry[1] -= 1
                if entry[1] <= 0:
                    self._faults.remove(entry)
                return fault
        return None

    def _handle(self, line: str) -> None:
        with self._changed:
            self._records.append(Record(time.monotonic(), line))
            reply = self._answer(line)
            fault = self._take_fault(line[:1])
            self._changed.notify_all()
        data = reply.encode() + b"\r\n"
        if fault is None:
            self._send(data)
        elif fault.kind == "slow":
            if not self._stopping.wait(fault.delay_s):
                self._send(data)
        elif fault.kind == "hangup":
            self._close_fds()
        elif fault.kind != "silent":
            self._send(_spoil(reply, fault))

    def _send(self, data: bytes) -> None:
        if self.pace:
            self._stopping.wait(len(data) * 10 / self.baud())
        os.write(self._master, data)
        with self._changed:
            self._sent.append(data)
            self._changed.notify_all()

    def _serve(self) -> None:
        pending = b""
        while not self._stopping.is_set() and not self.hung_up.is_set():
            if self._hangup.is_set():
                self._close_fds()
                return
            ready, _, _ = select.select([self._master], [], [], 0.02)
            if not ready:
                continue
            try:
                pending += os.read(self._master, 4096)
            except OSError:
                return
            *lines, pending = _LINE_END.split(pending)
            for raw in lines:
                if raw and not self.hung_up.is_set():
                    self._handle(raw.decode("ascii", "replace"))

    def _close_fds(self) -> None:
        if not self.hung_up.is_set():
            self.hung_up.set()
            os.close(self._master)
            os.close(self._slave)


def _spoil(reply: str, fault: Fault) -> bytes:
    """What a fault of a replacing kind sends instead of ``reply`` (given without terminator)."""
    letter, *values = reply.split(",")
    if fault.kind == "garbage":
        return fault.payload
    if fault.kind == "wrong-letter":
        return ",".join(["x", *values]).encode() + b"\r\n"
    if fault.kind == "short":
        fields = [letter, *values[:-1]] if values else [letter, "0"]
        return ",".join(fields).encode() + b"\r\n"
    if fault.kind == "out-of-range":
        return ",".join([letter] + ["4096"] * len(values)).encode() + b"\r\n"
    return reply.encode()[: max(1, len(reply) // 2)]  # partial
