"""Khepera II over a serial line: the robot's ASCII protocol through pyserial.

URL: ``khepera+serial:///dev/ttyUSB0?baud=38400&max_speed=10&timeout_s=0.5&retries=3``

* ``baud``: 9600, 19200, 38400 (default) or 115200;
* ``max_speed``: integer motor units (pulses per 10 ms) that normalised 1.0 maps to, 1..127,
  default 10 (the range seed 000 used);
* ``timeout_s``: the longest any one call (command, re-synchronisation and retries included) may
  block, 0.01..10 s, default 0.5;
* ``retries``: resends after a reply that does not parse, 0..10, default 3.

Protocol: a command is an upper-case letter and comma-separated integer arguments ended by
``\\r\\n``; the robot answers with the lower-case letter and its values, ended by ``\\r\\n`` (a bare
``\\n`` is accepted, blank lines are skipped). The driver uses::

    D,l,r   set wheel speeds, motor units          -> d
    E       read wheel speeds, motor units         -> e,l,r
    H       read encoder positions, pulses         -> h,l,r
    G,l,r   set encoder positions, pulses          -> g
    N       eight proximity values, 0..1023        -> n,v1,...,v8
    O       eight ambient light values, 0..1023    -> o,v1,...,v8

``read()`` sends N, O, E and H, in that order (four round trips, about 30 ms of wire time at
38400 baud): proximity, ambient, wheel speeds (E / max_speed) and odometry (x m, y m, heading rad)
integrated from H between reads (0.08 mm per pulse, wheel base 0.053 m, along the arc constant
wheel speeds would describe), relative to the pose at open or at the last :meth:`reset_odometry`;
``time_s`` is ``time.monotonic()`` when N was sent. ``set_wheels`` and ``stop`` send ``D,l,r``;
``close()`` sends ``D,0,0`` first. Opening reads H once, which checks that the robot answers at
that baud rate.

Failures: a reply that does not parse (wrong letter, wrong count, garbage, value out of range) makes
the driver wait for the line to go quiet, flush its input and resend (every command here is
idempotent), up to ``retries`` times, then raise DriverProtocolError. No valid reply before the
deadline raises DriverTimeout; that is not resent. Input is flushed before every command, so a late
reply is discarded, or at worst taken for the answer to the next command of the same letter (a
reading one call old). A hang-up or unplugged device raises DriverDisconnected (open a new driver
once it is back); a missing device at open raises DriverNotFound. Every message names the port.
The Khepera II has no dead-man timer: a controller that dies without closing leaves it driving.

Not thread-safe: use one driver from one thread.
"""

from __future__ import annotations

import errno
import logging
import math
import re
import select
import termios
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any
from urllib.parse import unquote

import serial

from drivers.base import Driver, DriverURL, Sensors, integrate_arc
from robotctl.errors import (
    ConfigError,
    DriverDisconnected,
    DriverError,
    DriverNotFound,
    DriverProtocolError,
    DriverTimeout,
)

log = logging.getLogger(__name__)

BAUD_RATES = (9600, 19200, 38400, 115200)
METRES_PER_PULSE = 0.08e-3
WHEEL_BASE_M = 0.053

_INT = re.compile(r"-?\d{1,10}")
# reply letter -> (number of values, lowest, highest)
_REPLIES = {
    "d": (0, 0, 0),
    "g": (0, 0, 0),
    "e": (2, -32768, 32767),
    "h": (2, -(2**31), 2**31 - 1),
    "n": (8, 0, 1023),
    "o": (8, 0, 1023),
}
_LINK_ERRORS = (serial.SerialException, OSError, termios.error)


def scale_speed(value: float, max_speed: int) -> int:
    """Normalised speed in [-1, 1] -> integer motor units, rounded half away from zero."""
    scaled = abs(value) * max_speed
    return int(math.copysign(math.floor(scaled + 0.5), value))


def parse_reply(line: bytes, letter: str) -> tuple[int, ...] | None:
    """Values of the reply ``letter,v1,...`` (without terminator); None if it does not parse."""
    count, lo, hi = _REPLIES[letter]
    fields = line.split(b",")
    if fields[0] != letter.encode() or len(fields) != count + 1:
        return None
    try:
        text = [f.decode("ascii") for f in fields[1:]]
    except UnicodeDecodeError:
        return None
    if not all(_INT.fullmatch(t) for t in text):
        return None
    values = tuple(int(t) for t in text)
    return values if all(lo <= v <= hi for v in values) else None


class KheperaSerialDriver(Driver):
    """A Khepera II on a serial port; see the module docstring for the protocol and failures."""

    def __init__(
        self, url: str, port: str, *, baud: int = 38400, max_speed: int = 10,
        timeout_s: float = 0.5, retries: int = 3,
    ) -> None:
        super().__init__(url)
        self.port, self.baud, self.max_speed = port, baud, max_speed
        self.timeout_s, self.retries = timeout_s, retries
        # a quiet line for 20 character times (10 bits each) means the robot has finished talking
        self._quiet_s = max(0.005, 200.0 / baud)
        self._buffer = b""
        self._serial = _open_serial(port, baud, timeout_s)
        self._pose = (0.0, 0.0, 0.0)
        try:
            self._positions = self._transact("H", "h")
        except DriverProtocolError as e:
            self._close()
            raise DriverProtocolError(f"{e} (is the robot set to {baud} baud?)") from e
        except BaseException:
            self._close()
            raise

    # -- Driver backend ------------------------------------------------------------------------
    def _set_wheels(self, left: float, right: float) -> None:
        left_units = scale_speed(left, self.max_speed)
        right_units = scale_speed(right, self.max_speed)
        self._transact(f"D,{left_units},{right_units}", "d")

    def _read(self) -> Sensors:
        time_s = time.monotonic()
        proximity = self._transact("N", "n")
        ambient = self._transact("O", "o")
        left, right = self._transact("E", "e")
        positions = self._transact("H", "h")
        self._integrate(positions)
        return Sensors(
            time_s=time_s,
            proximity=tuple(float(v) for v in proximity),
            ambient=tuple(float(v) for v in ambient),
            wheel_speeds=(left / self.max_speed, right / self.max_speed),
            odometry=self._pose,
        )

    def _close(self) -> None:
        try:
            self._serial.close()
        except _LINK_ERRORS as e:
            log.debug("%s: error while closing the port: %s", self.port, e)

    # -- Khepera extras ------------------------------------------------------------------------
    def reset_odometry(self) -> None:
        """Zero the encoders (``G,0,0``) and the odometry pose."""
        self._check_open()
        self._transact("G,0,0", "g")
        self._positions = (0, 0)
        self._pose = (0.0, 0.0, 0.0)

    # -- internals -----------------------------------------------------------------------------
    def _integrate(self, positions: tuple[int, ...]) -> None:
        """Advance the pose along the arc the encoder steps since the last reading describe."""
        d_left = (positions[0] - self._positions[0]) * METRES_PER_PULSE
        d_right = (positions[1] - self._positions[1]) * METRES_PER_PULSE
        self._positions = positions
        self._pose = integrate_arc(self._pose, d_left, d_right, WHEEL_BASE_M)

    def _transact(self, command: str, letter: str) -> tuple[int, ...]:
        """Send ``command``, return the values of its ``letter`` reply; resync on garbage."""
        deadline = time.monotonic() + self.timeout_s
        request = command.encode("ascii") + b"\r\n"
        bad: list[bytes] = []
        with self._link(command):
            for _ in range(self.retries + 1):
                self._flush()
                self._serial.write(request)
                line = self._read_line(deadline)
                if line is None:
                    partial = f"; got {self._buffer!r} without a line end" if self._buffer else ""
                    after = f" after {len(bad)} unparseable, last {bad[-1]!r}" if bad else ""
                    raise DriverTimeout(
                        f"{self.port}: no valid reply to {command!r} within {self.timeout_s} s"
                        f"{after}{partial}"
                    )
                values = parse_reply(line, letter)
                if values is not None:
                    return values
                bad.append(line)
                log.debug("%s: reply %r to %r does not parse; resynchronising", self.port,
                          line, command)
                self._wait_quiet(deadline)
        count = _REPLIES[letter][0]
        expected = letter + "".join(f",v{i + 1}" for i in range(count))
        raise DriverProtocolError(
            f"{self.port}: reply to {command!r} does not parse after {len(bad)} attempts: "
            f"got {bad[-1]!r}, expected {expected!r}"
        )

    @contextmanager
    def _link(self, command: str) -> Iterator[None]:
        """Turn pyserial and OS errors into DriverErrors naming the port and the command."""
        try:
            yield
        except DriverError:
            raise  # DriverTimeout is an OSError too: keep it as it is
        except serial.SerialTimeoutException as e:
            raise DriverTimeout(f"{self.port}: could not send {command!r} in time ({e})") from e
        except _LINK_ERRORS as e:
            # termios.error carries (errno, text) without formatting them
            plain = isinstance(e, termios.error) and len(e.args) == 2
            why = f"[Errno {e.args[0]}] {e.args[1]}" if plain else str(e)
            raise DriverDisconnected(
                f"{self.port}: link lost during {command!r} (unplugged or hung up?): {why}"
            ) from e

    def _flush(self) -> None:
        self._buffer = b""
        self._serial.reset_input_buffer()

    def _receive(self, timeout_s: float) -> bytes:
        """Bytes that arrive within ``timeout_s`` (empty if none); raises on a hang-up."""
        ready, _, _ = select.select([self._serial.fileno()], [], [], max(0.0, timeout_s))
        if not ready:
            return b""
        return self._serial.read(max(1, self._serial.in_waiting))

    def _read_line(self, deadline: float) -> bytes | None:
        """The next non-blank line without its terminator, or None at the deadline."""
        while True:
            while b"\n" in self._buffer:
                line, _, self._buffer = self._buffer.partition(b"\n")
                line = line.rstrip(b"\r")
                if line:
                    return line
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self._buffer += self._receive(remaining)

    def _wait_quiet(self, deadline: float) -> None:
        """Discard input until nothing arrives for a few character times (or the deadline)."""
        while time.monotonic() < deadline:
            if not self._receive(min(self._quiet_s, deadline - time.monotonic())):
                return


def _open_serial(port: str, baud: int, timeout_s: float) -> serial.Serial:
    """Open ``port`` raw 8N1, non-blocking reads, exclusively; errors name the port."""
    try:
        return serial.Serial(
            port, baudrate=baud, timeout=0, write_timeout=timeout_s, exclusive=True
        )
    except serial.SerialException as e:
        if e.errno in (errno.ENOENT, errno.ENODEV, errno.ENXIO):
            raise DriverNotFound(f"{port}: no such serial device") from e
        if e.errno == errno.EACCES:
            raise DriverError(f"{port}: permission denied (is the user in group dialout?)") from e
        if e.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
            raise DriverError(f"{port}: in use by another program") from e
        raise DriverError(f"{port}: cannot open the serial port: {e}") from e
    except (OSError, ValueError) as e:
        raise DriverError(f"{port}: cannot open the serial port: {e}") from e


def open_url(url: DriverURL, **options: Any) -> KheperaSerialDriver:
    """Open ``khepera+serial://<device path>?baud=...``; ``options`` are URL options given in code.

    An option given both in the URL and in ``options`` is a ConfigError.
    """
    for key, value in options.items():
        if key in url.params:
            raise ConfigError(f"driver URL {url.text!r}: option {key!r} given twice")
        url.params[key] = str(value)
    if url.host or not url.path or url.path == "/":
        raise ConfigError(
            f"driver URL {url.text!r}: expected khepera+serial://<device path>, "
            "e.g. khepera+serial:///dev/ttyUSB0 (three slashes)"
        )
    baud = url.take_int("baud", 38400, allowed=BAUD_RATES)
    max_speed = url.take_int("max_speed", 10, lo=1, hi=127)
    timeout_s = url.take_float("timeout_s", 0.5, lo=0.01, hi=10.0)
    retries = url.take_int("retries", 3, lo=0, hi=10)
    url.finish()
    return KheperaSerialDriver(
        url.text, unquote(url.path), baud=baud, max_speed=max_speed, timeout_s=timeout_s,
        retries=retries,
    )
