"""Thymio II over its own wire: ``thymio+serial://`` and ``thymio+tcp://``, no medulla, no D-Bus.

URLs::

    thymio+serial:///dev/ttyACM0                      USB (prefer /dev/serial/by-id/usb-...)
    thymio+serial:///dev/ttyACM0?node=12345           a Wireless dongle with several robots
    thymio+tcp://localhost:33333                      asebaplayground's robot, a serial-TCP bridge

Options (both schemes): ``node`` (the Aseba node id, needed only when several answer),
``max_speed`` (motor units for 1.0, 1..500, default 500), ``watchdog_ms`` (the on-robot dead-man,
100..30000, default 500), ``timeout_s`` (the longest one call waits, 0.1..60, default 2),
``dead_s`` (no reply for this long and the node is taken for dead, 0.3..60, default 0.8: a lost
robot is noticed within a second; more on a link whose replies can stall, e.g. a simulator on a
starved machine). The port of ``thymio+tcp`` defaults to 33333.

At open the driver lists the nodes (LIST_NODES every second on serial, after 200 ms), reads the
node's description (variable addresses differ between robot and playground), zeroes the motor
targets and loads :func:`drivers.aseba_program.dead_man_program` with SET_BYTECODE + RUN, then
reads its token back. The program has the semantics of ``thymio.aesl``: wheel commands are the
user event ``(left, right)`` in motor units, which re-arms a countdown; the motors stop 0.8 to
0.9 ``watchdog_ms`` after the last one; a non-zero command is re-sent every ``watchdog_ms / 3``
by a keep-alive thread until the next command, so a held command lasts while this process lives.

**Sensing is one GET_VARIABLES of 17 words**: the program copies prox.horizontal (7),
prox.ground.delta (2), motor.left/right.speed (2) and acc (3) into a block of user data in
the handlers of the native events that refresh them, beside its heartbeat, its token and its
countdown; names and units are those of ``thymio+dbus``.

Failures: the transport failing (port gone, connection closed) fails every call at once with
DriverDisconnected naming the port. A watcher reads the block itself when no ``read()`` did for
0.2 s; no reply for ``dead_s`` makes the node dead (DriverDisconnected, every call at once)
until it answers again; replies with a frozen heartbeat mean the program halted: the driver zeroes
the targets and reloads it. A fault reported by the VM (NodeFault) is raised by the next call,
after the targets were zeroed and the program reloaded. To reconnect after DriverDisconnected,
close the driver and open a new one: opening zeroes the targets and reloads the program.

Not thread-safe: use one driver from one thread (its own threads are internal).
"""

from __future__ import annotations

import errno
import logging
import os
import random
import select
import socket
import threading
import time
from typing import Any

import serial

from drivers import aseba
from drivers.aseba import AsebaLink, NodeFault, Transport
from drivers.aseba_program import (
    ACC,
    BEAT,
    BLOCK_LENGTH,
    GROUND,
    PROX,
    SPEED,
    TOKEN,
    WHEELS_EVENT,
    Layout,
    dead_man_program,
)
from drivers.base import Driver, DriverURL, Sensors
from robotctl.errors import (
    ConfigError,
    DriverDisconnected,
    DriverError,
    DriverNotFound,
    DriverProtocolError,
)

log = logging.getLogger(__name__)

THYMIO_MAX_SPEED = 500
DEFAULT_TCP_PORT = 33333
POLL_S = 0.2  # the watcher reads the block when no read() came back for this long, s
DEAD_S = 0.8  # default dead_s: no reply (or a frozen heartbeat) this long: dead (or halted), s
RETRY_S = 0.12  # a request unanswered this long is taken for lost and sent again, s
SERIAL_SETTLE_S = 0.2  # after opening a serial port, before the first LIST_NODES, s


# -- transports ----------------------------------------------------------------------------------
class TcpTransport:
    """A TCP connection to an Aseba node (asebaplayground's robot, a bridge)."""

    def __init__(self, host: str, port: int, timeout_s: float) -> None:
        self.name = f"{host}:{port}"
        try:
            self._sock = socket.create_connection((host, port), timeout=timeout_s)
        except OSError as e:
            kind = DriverNotFound if isinstance(e, ConnectionRefusedError | socket.gaierror) \
                else DriverError
            raise kind(f"{self.name}: cannot connect: {e} (is the playground running?)") from e
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock.settimeout(None)

    def read(self, timeout_s: float) -> bytes:
        if not select.select([self._sock], [], [], timeout_s)[0]:
            return b""
        data = self._sock.recv(65536)
        if not data:
            raise ConnectionResetError("the other end closed the connection")
        return data

    def write(self, data: bytes) -> None:
        self._sock.sendall(data)

    def close(self) -> None:
        self._sock.close()


class SerialTransport:
    """A Thymio's USB CDC-ACM port (or a pseudo-terminal): 115200 8N1, DTR set."""

    def __init__(self, path: str, timeout_s: float) -> None:
        self.name = path
        try:
            self._serial = serial.Serial(path, baudrate=115200, timeout=0,
                                         write_timeout=timeout_s, exclusive=True)
        except serial.SerialException as e:
            if e.errno in (errno.ENOENT, errno.ENODEV, errno.ENXIO):
                raise DriverNotFound(f"{path}: no such serial device") from e
            if e.errno == errno.EACCES:
                raise DriverError(f"{path}: permission denied (is the user in group dialout?)"
                                  ) from e
            raise DriverError(f"{path}: cannot open the serial port: {e}") from e
        try:
            self._serial.dtr = True  # the firmware only transmits with DTR set
        except OSError as e:
            if e.errno not in (errno.ENOTTY, errno.EINVAL):  # a pseudo-terminal has no DTR
                self._serial.close()
                raise DriverError(f"{path}: cannot set DTR: {e}") from e
        self._fd = self._serial.fileno()

    def read(self, timeout_s: float) -> bytes:
        if not select.select([self._fd], [], [], timeout_s)[0]:
            return b""
        data = os.read(self._fd, 65536)
        if not data:
            raise OSError(errno.EIO, "the device hung up")
        return data

    def write(self, data: bytes) -> None:
        self._serial.write(data)

    def close(self) -> None:
        self._serial.close()


# -- the driver ----------------------------------------------------------------------------------
def to_thymio_units(value: float, max_speed: int) -> int:
    """A normalised speed in [-1, 1] -> ``motor.*.target`` units in [-max_speed, max_speed]."""
    return round(value * max_speed)


class ThymioDirectDriver(Driver):
    """A Thymio II (or playground robot) spoken to directly; see the module docstring.

    Args:
        url: the URL text.
        transport: an open byte pipe to the Aseba network (closed with the driver).
        node: the node id to drive, or None for the only one that answers.
        max_speed, watchdog_ms, timeout_s, dead_s: as the URL options.
        settle_s: wait this long after opening before LIST_NODES (serial: 0.2 s).
    """

    def __init__(self, url: str, transport: Transport, *, node: int | None = None,
                 max_speed: int = THYMIO_MAX_SPEED, watchdog_ms: int = 500,
                 timeout_s: float = 2.0, dead_s: float = DEAD_S, settle_s: float = 0.0) -> None:
        super().__init__(url)
        self.where = transport.name
        self.max_speed, self.watchdog_ms, self.timeout_s = max_speed, watchdog_ms, timeout_s
        self.dead_s = dead_s
        self.node = -1
        self.layout: Layout | None = None
        self.token = 0
        self.loads = 0  # how many times the program was loaded (reloads after faults count)
        self._held = (0, 0)
        self._last_sent = 0.0
        self._beat: int | None = None
        self._beat_at = self._answered_at = time.monotonic()
        self._dead: DriverDisconnected | None = None
        self._fault: NodeFault | None = None  # to raise from the next call
        self._reload = threading.Event()
        self._stopping = threading.Event()
        self._link = AsebaLink(transport, on_fault=self._on_fault)
        self._thread = threading.Thread(target=self._serve, name=f"thymio {self.where}",
                                         daemon=True)
        try:
            if settle_s:
                time.sleep(settle_s)
            self._open(node)
        except BaseException:
            self._link.close()
            raise
        self._thread.start()

    # -- opening ---------------------------------------------------------------------------------
    def _open(self, wanted: int | None) -> None:
        nodes = self._link.list_nodes(self.timeout_s)
        if not nodes:
            raise DriverNotFound(f"{self.where}: no Aseba node answered LIST_NODES within "
                                 f"{self.timeout_s:g} s (robot off, or not its port?)")
        ids = ", ".join(str(n) for n in sorted(nodes))
        if wanted is not None and wanted not in nodes:
            raise DriverNotFound(f"{self.where}: node {wanted} did not answer (nodes: {ids})")
        if wanted is None and len(nodes) > 1:
            raise DriverError(f"{self.where}: several nodes answer ({ids}): choose one with "
                              "?node=<id>")
        self.node = wanted if wanted is not None else next(iter(nodes))
        self._link.node_filter = {self.node}
        self.description = self._link.describe(self.node, self.timeout_s)
        self._load()

    def _load(self) -> None:
        """Zero the targets, load the program, run it and read its token back."""
        self.token = random.randint(1, 32767)
        words, self.layout = dead_man_program(self.description, self.watchdog_ms, self.token,
                                              self.where)
        self._zero_targets()
        self._link.set_bytecode(self.node, words)
        self._link.send(aseba.RUN, [self.node])
        deadline = time.monotonic() + self.timeout_s
        while True:
            values = self._get_block(max(0.05, deadline - time.monotonic()))
            if values[TOKEN] == self.token:
                break
            if time.monotonic() > deadline:
                raise DriverProtocolError(
                    f"{self.where}: node {self.node}: the on-robot program did not load "
                    f"(its token reads {values[TOKEN]}, expected {self.token})")
            time.sleep(0.01)
        self.loads += 1
        self._beat, self._beat_at = values[BEAT], time.monotonic()
        log.debug("%s: program loaded (%d words, token %d)", self.where, len(words), self.token)

    # -- the Driver backend ----------------------------------------------------------------------
    def _set_wheels(self, left: float, right: float) -> None:
        self._check_link()
        targets = to_thymio_units(left, self.max_speed), to_thymio_units(right, self.max_speed)
        self._held = targets
        try:
            self._send_wheels()
        except DriverError:
            self._held = (0, 0)
            raise

    def stop(self) -> None:
        """Zero the motor targets (SET_VARIABLES) and read them back, re-sending until they are."""
        self._check_open()
        self._check_link()
        self._held = (0, 0)
        deadline = time.monotonic() + self.timeout_s
        layout = self._layout()
        while True:
            self._zero_targets()
            remaining = max(0.05, deadline - time.monotonic())
            if layout.adjacent:
                targets = self._link.get_variables(self.node, layout.targets, 2,
                                                   timeout_s=remaining)
            else:
                targets = tuple(self._link.get_variables(self.node, a, 1, timeout_s=remaining)[0]
                                for a in (layout.targets, layout.right_target))
            if targets == (0, 0):
                return
            if time.monotonic() > deadline:
                raise DriverProtocolError(f"{self.where}: node {self.node}: the motor targets "
                                          f"read {targets} after a stop")

    def _read(self) -> Sensors:
        self._check_link()
        values = self._get_block(self.timeout_s)
        if values[TOKEN] != self.token:  # a reply spoilt on the line? Ask again
            values = self._get_block(self.timeout_s)
        if values[TOKEN] != self.token:  # rebooted, or someone loaded another program
            log.warning("%s: node %d lost the program (token %d); reloading", self.where,
                        self.node, values[TOKEN])
            self._held = (0, 0)
            self._load()
            values = self._get_block(self.timeout_s)
        m = self.max_speed
        return Sensors(
            time_s=time.monotonic(),
            proximity=tuple(float(x) for x in values[PROX : PROX + 7]),
            ground=(float(values[GROUND]), float(values[GROUND + 1])),
            wheel_speeds=(values[SPEED] / m, values[SPEED + 1] / m),
            acceleration=tuple(float(x) for x in values[ACC : ACC + 3]),
        )

    def _close(self) -> None:
        self._stopping.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        self._link.close()

    def __repr__(self) -> str:
        state = "closed" if self.closed else "dead" if self._dead or self._link.lost else "loaded"
        return f"<{type(self).__name__} {self.url} node {self.node} {state}>"

    # -- internals -------------------------------------------------------------------------------
    def _check_link(self) -> None:
        if self._link.lost is not None:
            raise DriverDisconnected(str(self._link.lost))
        if self._dead is not None:
            raise DriverDisconnected(str(self._dead))
        fault, self._fault = self._fault, None
        if fault is not None:
            raise fault

    def _layout(self) -> Layout:
        if self.layout is None:
            raise DriverError(f"{self.where}: no program loaded")
        return self.layout

    def _get_block(self, timeout_s: float) -> tuple[int, ...]:
        values = self._link.get_variables(self.node, self._layout().block, BLOCK_LENGTH,
                                          timeout_s=timeout_s)
        self._note(values)
        return values

    def _note(self, values: tuple[int, ...]) -> None:
        now = time.monotonic()
        self._answered_at = now
        if values[BEAT] != self._beat:
            self._beat, self._beat_at = values[BEAT], now
            if self._dead is not None:
                log.info("%s: node %d answers again", self.where, self.node)
                self._dead = None

    def _zero_targets(self) -> None:
        layout = self._layout()
        if layout.adjacent:
            self._link.set_variables(self.node, layout.targets, [0, 0])
        else:
            self._link.set_variables(self.node, layout.targets, [0])
            self._link.set_variables(self.node, layout.right_target, [0])

    def _send_wheels(self) -> None:
        self._last_sent = time.monotonic()
        self._link.emit(WHEELS_EVENT, self._held)

    def _on_fault(self, fault: NodeFault) -> None:  # on the reader thread
        self._held = (0, 0)
        self._fault = fault  # the next call raises it (a halted VM still answers reads)
        self._reload.set()

    def _serve(self) -> None:
        """Keep-alive, dead node watcher and reloads, every 20 ms until closed."""
        period = self.watchdog_ms / 3000
        poll: Any = None
        poll_at = 0.0
        while not self._stopping.wait(0.02):
            if self._link.lost is not None:
                return
            now = time.monotonic()
            try:
                if self._reload.is_set():
                    self._reload.clear()
                    log.warning("%s: zeroing the targets and reloading the program", self.where)
                    self._load()
                    continue
                if self._held != (0, 0) and now - self._last_sent >= period and not self._dead:
                    self._send_wheels()
                if poll is not None and poll.done():
                    if poll.exception() is None:
                        self._note(poll.result())
                    poll = None
                elif poll is not None and now - poll_at > RETRY_S:
                    poll.cancel()
                    poll = None  # lost: ask again
                if poll is None and now - self._answered_at > POLL_S:
                    layout = self.layout
                    if layout is not None:
                        poll, poll_at = self._link.request_variables(
                            self.node, layout.block, BLOCK_LENGTH), now
                self._judge(time.monotonic())
            except DriverError as e:
                log.debug("%s: watcher: %s", self.where, e)

    def _judge(self, now: float) -> None:
        if self._dead is not None or now - self._beat_at <= self.dead_s:
            return
        if now - self._answered_at <= self.dead_s:  # it answers, its heartbeat is frozen: halted
            log.warning("%s: node %d answers but its heartbeat stopped: program halted",
                        self.where, self.node)
            self._held = (0, 0)
            self._reload.set()
            self._beat_at = now
            return
        self._held = (0, 0)
        self._dead = DriverDisconnected(
            f"{self.where}: node {self.node} stopped answering: no reply for "
            f"{now - self._answered_at:.1f} s (robot off, its simulator killed or the line cut?)")
        log.info("%s", self._dead)
        self._link.fail_waiting(self._dead)


# -- URLs ----------------------------------------------------------------------------------------
def _options(url: DriverURL, options: dict[str, Any]) -> dict[str, Any]:
    for key, value in options.items():
        if key in url.params:
            raise ConfigError(f"driver URL {url.text!r}: option {key!r} given twice")
        url.params[key] = str(value)
    raw_node = url.take("node")
    node = None
    if raw_node is not None:
        url.params["node"] = raw_node
        node = url.take_int("node", 0, lo=0, hi=65535)
    parsed = {
        "node": node,
        "max_speed": url.take_int("max_speed", THYMIO_MAX_SPEED, lo=1, hi=THYMIO_MAX_SPEED),
        "watchdog_ms": url.take_int("watchdog_ms", 500, lo=100, hi=30000),
        "timeout_s": url.take_float("timeout_s", 2.0, lo=0.1, hi=60.0),
        "dead_s": url.take_float("dead_s", DEAD_S, lo=0.3, hi=60.0),
    }
    url.finish()
    return parsed


def open_serial(url: DriverURL, **options: Any) -> ThymioDirectDriver:
    """Open ``thymio+serial://<device path>?node=&max_speed=&watchdog_ms=&timeout_s=&dead_s=``."""
    if url.host or not url.path or url.path == "/":
        raise ConfigError(f"driver URL {url.text!r}: expected thymio+serial://<device path>, "
                          "e.g. thymio+serial:///dev/ttyACM0 (three slashes)")
    parsed = _options(url, options)
    transport = SerialTransport(url.path, parsed["timeout_s"])
    return ThymioDirectDriver(url.text, transport, settle_s=SERIAL_SETTLE_S, **parsed)


def open_tcp(url: DriverURL, **options: Any) -> ThymioDirectDriver:
    """Open ``thymio+tcp://host[:port]?node=&max_speed=&watchdog_ms=&timeout_s=&dead_s=``."""
    host, _, port_text = url.host.rpartition(":") if ":" in url.host else (url.host, "", "")
    if not host or url.path not in ("", "/"):
        raise ConfigError(f"driver URL {url.text!r}: expected thymio+tcp://host:port, "
                          f"e.g. thymio+tcp://localhost:{DEFAULT_TCP_PORT}")
    try:
        port = int(port_text) if port_text else DEFAULT_TCP_PORT
    except ValueError:
        raise ConfigError(f"driver URL {url.text!r}: port must be a number, got {port_text!r}"
                          ) from None
    if not 0 < port < 65536:
        raise ConfigError(f"driver URL {url.text!r}: port must be in 1..65535, got {port}")
    parsed = _options(url, options)
    transport = TcpTransport(host, port, parsed["timeout_s"])
    return ThymioDirectDriver(url.text, transport, **parsed)
