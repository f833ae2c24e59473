"""Thymio II through asebamedulla on D-Bus: ``thymio+dbus://session/<node>`` (or ``system``).

At connect time the driver loads ``thymio.aesl`` (beside this module) with medulla's
``LoadScripts``. That on-robot program

* takes wheel commands as the global event ``robotctl.wheels(left, right)`` (Thymio units,
  -500..500) and writes them to ``motor.left.target`` / ``motor.right.target``;
* runs a dead-man timer: when no command has arrived for ``watchdog_ms`` the robot stops its
  motors by itself, so a crashed or killed controller cannot leave it driving;
* packs every sensor the controller reads into the user array ``robotctl.sensors``, so that
  :meth:`~drivers.base.Driver.read` is one ``GetVariable`` round trip;
* counts a heartbeat in that array every ``BEAT_MS``.

A non-zero command is re-sent every ``watchdog_ms / 3`` until the next command, so one
``set_wheels`` holds for as long as the caller wants (a stop-and-go action of seconds); a dead
process re-sends nothing and the robot stops. The asyncio loop (dbus-next) lives on a private
daemon thread; every public call returns or raises within about ``timeout_s``.

Medulla going away (service ``ch.epfl.mobots.Aseba`` gone, or owned by a new process) makes
commands fail fast with :class:`DriverDisconnected` and drops the held command; the first command
after medulla is back waits (up to ``timeout_s``) for the node, reloads the program and succeeds.

A dead node (its playground killed, its program halted) is invisible to commands: medulla keeps
the node listed and accepts every event. So a watcher task reads the heartbeat whenever no
``read()`` has seen it for ``POLL_S``; when it has not advanced for ``STALE_S`` while medulla
still answers, the node is taken for dead: the held command ends and every public call raises
DriverDisconnected (a ``read()`` waiting for the node too) until the heartbeat advances again or
medulla is replaced. A hung medulla is not a dead node: calls then raise DriverTimeout.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import logging
import os
import tempfile
import threading
import time
from collections.abc import Awaitable, Callable, Coroutine
from dataclasses import dataclass
from pathlib import Path
from string import Template
from typing import Any, TypeVar
from xml.sax.saxutils import escape

from dbus_next import BusType, Message, MessageType
from dbus_next.aio import MessageBus

from drivers.base import Driver, DriverURL, Sensors
from robotctl.errors import (
    ConfigError,
    DriverDisconnected,
    DriverError,
    DriverNotFound,
    DriverProtocolError,
    DriverTimeout,
)

log = logging.getLogger(__name__)

SERVICE = "ch.epfl.mobots.Aseba"
INTERFACE = "ch.epfl.mobots.AsebaNetwork"
WHEELS_EVENT = "robotctl.wheels"
SENSORS_VARIABLE = "robotctl.sensors"
SENSORS_LENGTH = 15  # prox.horizontal 7, prox.ground.delta 2, motor speeds 2, acc 3, beat 1
BEAT_INDEX = 14  # the heartbeat's place in the array
BEAT_MS = 50  # the on-robot heartbeat period (timer1), ms
POLL_S = 0.2  # the watcher reads the heartbeat itself when no read() came back for this long, s
STALE_S = 0.4  # a heartbeat this long without advancing makes the watcher check the node, s
PROBE_S = 0.25  # medulla must answer GetNodesList within this to blame the node, s
CONFIRM_S = 0.2  # after each of two such answers the node has this long to show its beat, s
_MARGIN_S = 0.25  # _run's wait beyond timeout_s: only a stuck event loop ever needs it, s
THYMIO_MAX_SPEED = 500  # |motor.*.target| the Thymio accepts
SCRIPT_TEMPLATE = Path(__file__).with_name("thymio.aesl")

_SYSTEM_BUS_DEFAULT = "unix:path=/var/run/dbus/system_bus_socket"  # as dbus-next uses
_DBUS = ("org.freedesktop.DBus", "/org/freedesktop/DBus", "org.freedesktop.DBus")
# Error replies meaning that medulla (or the whole bus) is gone rather than that it refused.
_GONE_ERRORS = frozenset({
    "org.freedesktop.DBus.Error.ServiceUnknown",
    "org.freedesktop.DBus.Error.NameHasNoOwner",
    "org.freedesktop.DBus.Error.NoReply",
    "org.freedesktop.DBus.Error.Disconnected",
})
_T = TypeVar("_T")


@dataclass(frozen=True)
class ThymioOptions:
    """What a ``thymio+dbus`` URL says.

    Attributes:
        node: Aseba node name, e.g. ``thymio-II`` (the URL path without its slash).
        system_bus: the URL host is ``system`` rather than ``session`` (unused with ``address``).
        address: explicit D-Bus address (``?address=unix:path=...``), or None for the named bus.
        max_speed: ``motor.*.target`` units for a normalised speed of 1.0, 1..500.
        watchdog_ms: the on-robot dead-man timer, ms, 100..30000.
        timeout_s: the longest one public call waits for medulla, s, 0.1..60.
    """

    node: str
    system_bus: bool = False
    address: str | None = None
    max_speed: int = THYMIO_MAX_SPEED
    watchdog_ms: int = 500
    timeout_s: float = 2.0


def parse_url(url: DriverURL) -> ThymioOptions:
    """Check a ``thymio+dbus://session|system/<node>?...`` URL; raises ConfigError."""
    if url.host not in ("session", "system"):
        raise ConfigError(
            f"driver URL {url.text!r}: bus must be 'session' or 'system', got {url.host!r}"
        )
    node = url.path.removeprefix("/")
    if not node or "/" in node:
        raise ConfigError(
            f"driver URL {url.text!r}: expected one Aseba node name as the path, "
            f"e.g. thymio+dbus://session/thymio-II"
        )
    options = ThymioOptions(
        node=node,
        system_bus=url.host == "system",
        address=url.take("address") or None,
        max_speed=url.take_int("max_speed", THYMIO_MAX_SPEED, lo=1, hi=THYMIO_MAX_SPEED),
        watchdog_ms=url.take_int("watchdog_ms", 500, lo=100, hi=30000),
        timeout_s=url.take_float("timeout_s", 2.0, lo=0.1, hi=60.0),
    )
    url.finish()
    return options


def open_url(url: DriverURL, **options: Any) -> ThymioDBusDriver:
    """Open the Thymio a ``thymio+dbus`` URL names (see :func:`parse_url` and ThymioOptions)."""
    if options:
        raise ConfigError(
            f"driver URL {url.text!r}: thymio+dbus takes its options in the URL, "
            f"got keyword(s) {', '.join(sorted(options))}"
        )
    return ThymioDBusDriver(url.text, parse_url(url))


def to_thymio_units(value: float, max_speed: int) -> int:
    """A normalised speed in [-1, 1] -> ``motor.*.target`` units in [-max_speed, max_speed]."""
    return round(value * max_speed)


def render_script(node: str, node_id: int, watchdog_ms: int) -> str:
    """The on-robot AESL program for ``node``: its timer stops the motors ``watchdog_ms`` after
    the last command was sent, and a second timer counts the heartbeat every ``BEAT_MS``.

    The timer ticks every ``watchdog_ms / 10`` (at least 10 ms); a command re-arms a countdown
    of ``watchdog_ms // tick - 1`` ticks, so the motors stop 0.8 to 0.9 ``watchdog_ms`` after the
    command reached the robot, which leaves a tenth for its trip there (about 30 to 60 ms
    through medulla and the playground).
    """
    tick_ms = max(10, round(watchdog_ms / 10))
    return Template(SCRIPT_TEMPLATE.read_text()).substitute(
        node=escape(node, {'"': "&quot;"}), node_id=node_id, tick_ms=tick_ms,
        watchdog_ticks=max(1, watchdog_ms // tick_ms - 1), beat_ms=BEAT_MS,
    )


class _LoopThread:
    """An asyncio event loop on a private daemon thread, driven with blocking calls."""

    def __init__(self, name: str) -> None:
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self.loop.run_forever, name=name, daemon=True)
        self._thread.start()

    def run(self, coro: Coroutine[Any, Any, _T], timeout_s: float, what: str) -> _T:
        future = asyncio.run_coroutine_threadsafe(coro, self.loop)
        try:
            return future.result(timeout_s)
        except DriverError:
            raise
        except concurrent.futures.TimeoutError:
            future.cancel()
            raise DriverTimeout(f"{what}: no answer within {timeout_s:g} s") from None

    def stop(self, timeout_s: float) -> None:
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            log.warning("%s: event loop thread did not stop within %g s", self._thread.name,
                        timeout_s)
        else:
            self.loop.close()


class ThymioDBusDriver(Driver):
    """A Thymio II (or playground node) driven through asebamedulla; see the module docstring.

    Args:
        url: the URL text, used in messages.
        options: node, bus, speed scale, watchdog and timeout (see ThymioOptions).
    """

    def __init__(self, url: str, options: ThymioOptions) -> None:
        super().__init__(url)
        self.options = options
        self.node = options.node
        self.max_speed = options.max_speed
        self.watchdog_ms = options.watchdog_ms
        self.timeout_s = options.timeout_s
        self._bus_type = BusType.SYSTEM if options.system_bus else BusType.SESSION
        self._address = options.address
        self._bus: MessageBus | None = None
        self._owner: str | None = None  # medulla's unique bus name while the program is loaded
        self._held = (0, 0)  # the last command in Thymio units, re-sent while non-zero
        self._last_sent = 0.0  # time.monotonic() of the last wheels event
        self._lock = asyncio.Lock()  # one wheels event at a time (caller or keep-alive)
        self._beat: int | None = None  # the last heartbeat value seen
        self._beat_at = 0.0  # time.monotonic() when it was first seen
        self._answered_at = 0.0  # when a read of the array last came back
        self._beat_poll: asyncio.Task[list[Any]] | None = None  # the watcher's GetVariable
        self._beat_poll_at = 0.0  # when that call was sent
        self._dead: str | None = None  # why the node is taken for dead (the error message)
        self._died = asyncio.Event()  # set while _dead is
        self._tasks: list[asyncio.Task[None]] = []  # keep-alive and watcher
        self._loop = _LoopThread(f"thymio-dbus {self.node}")
        try:
            self._run(self._open())
        except BaseException:
            self._close()
            raise

    # -- the blocking face -------------------------------------------------------------------
    def _run(self, coro: Coroutine[Any, Any, _T]) -> _T:
        # Each coroutine keeps its own deadline, timeout_s from its start; the margin only
        # catches a stuck loop, so that no call waits much more than timeout_s.
        return self._loop.run(coro, self.timeout_s + _MARGIN_S, self.url)

    def _set_wheels(self, left: float, right: float) -> None:
        targets = to_thymio_units(left, self.max_speed), to_thymio_units(right, self.max_speed)
        self._run(self._command(targets))

    def _read(self) -> Sensors:
        v = self._run(self._on_robot(self._get_sensors))
        return Sensors(
            time_s=time.monotonic(),
            proximity=tuple(float(x) for x in v[0:7]),
            ground=(float(v[7]), float(v[8])),
            wheel_speeds=(v[9] / self.max_speed, v[10] / self.max_speed),
            acceleration=(float(v[11]), float(v[12]), float(v[13])),
        )

    def _close(self) -> None:
        try:
            self._loop.run(self._shutdown(), self.timeout_s, self.url)
        except DriverError as e:  # e names the URL
            log.warning("could not release the bus connection: %s", e)
        finally:
            self._loop.stop(self.timeout_s)

    def __repr__(self) -> str:
        state = "closed" if self.closed else (
            "dead" if self._dead else "loaded" if self._owner else "disconnected")
        return f"<{type(self).__name__} {self.url} {state}>"

    # -- on the loop thread -------------------------------------------------------------------
    def _where(self) -> str:
        if self._address:
            return "D-Bus address in the URL"  # the URL is in every message already
        if self._bus_type is BusType.SYSTEM:
            address = os.environ.get("DBUS_SYSTEM_BUS_ADDRESS", _SYSTEM_BUS_DEFAULT)
            return f"system bus ({address})"
        address = os.environ.get("DBUS_SESSION_BUS_ADDRESS")
        return f"session bus ({address or 'DBUS_SESSION_BUS_ADDRESS is not set'})"

    async def _open(self) -> None:
        await self._ensure_loaded(time.monotonic() + self.timeout_s, missing=DriverNotFound)
        loop = asyncio.get_running_loop()
        self._tasks = [loop.create_task(self._keep_alive()), loop.create_task(self._watch_node())]

    async def _shutdown(self) -> None:
        self._drop_beat_poll()
        for task in self._tasks:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        if self._bus is not None:
            bus, self._bus = self._bus, None
            bus.disconnect()
            with contextlib.suppress(Exception):  # it may have broken already; we are leaving
                await asyncio.wait_for(bus.wait_for_disconnect(), 1.0)

    async def _connect(self, deadline: float, missing: type[DriverError]) -> MessageBus:
        if self._bus is not None and self._bus.connected:
            return self._bus
        self._bus = None
        try:
            bus = await asyncio.wait_for(
                MessageBus(bus_address=self._address, bus_type=self._bus_type).connect(),
                max(0.0, deadline - time.monotonic()),
            )
        except Exception as e:  # dbus-next raises many kinds: bad address, refused, auth...
            raise missing(f"{self.url}: cannot connect to the {self._where()}: {e!r}") from e
        bus.add_message_handler(self._on_bus_message)
        self._bus = bus
        rule = (f"type='signal',sender='{_DBUS[0]}',interface='{_DBUS[2]}',"
                f"member='NameOwnerChanged',arg0='{SERVICE}'")
        await self._call("AddMatch", "s", [rule], deadline, to=_DBUS)
        return bus

    def _on_bus_message(self, msg: Message) -> None:
        if (msg.message_type is MessageType.SIGNAL and msg.sender == _DBUS[0]
                and msg.member == "NameOwnerChanged" and msg.body[:1] == [SERVICE]
                and msg.body[2] != self._owner):
            self._forget(f"medulla changed from {self._owner} to {msg.body[2] or 'nobody'}")

    def _forget(self, why: str) -> None:
        """Medulla is gone or new: the program must be reloaded and the held command ends.

        A dead node is forgotten too: the reload finds out whether the node is there.
        """
        if self._owner is not None:
            log.info("%s: %s", self.url, why)
        self._owner = None
        self._held = (0, 0)
        self._beat = None
        self._set_dead(None)
        self._drop_beat_poll()

    async def _ensure_loaded(self, deadline: float, missing: type[DriverError]) -> None:
        """Connect, find medulla and the node, and load the program, unless that is done."""
        if self._owner is not None and self._bus is not None and self._bus.connected:
            return
        self._forget("the bus connection was lost")
        await self._connect(deadline, missing)
        reply = await self._call("GetNameOwner", "s", [SERVICE], deadline, to=_DBUS, gone=missing)
        owner = reply[0]
        node_id = await self._wait_for_node(deadline, missing)
        try:
            await self._load_script(node_id, deadline)
        except DriverDisconnected as e:  # e names the URL already: add the hint only
            raise missing(
                f"{e} (medulla quits during LoadScripts without a real locale: "
                "generate en_US.UTF-8 and start it with LANG=en_US.UTF-8 LC_ALL=en_US.UTF-8)"
            ) from e
        except DriverProtocolError as e:
            raise DriverProtocolError(
                f"{e}: the on-robot program did not load (see medulla's log)"
            ) from e
        self._owner = owner

    async def _load_script(self, node_id: int, deadline: float) -> None:
        """LoadScripts from a file that lives only while medulla reads it, then check the array."""
        with tempfile.NamedTemporaryFile("w", prefix="robotctl-", suffix=".aesl",
                                         delete=False) as f:
            f.write(render_script(self.node, node_id, self.watchdog_ms))
        path = Path(f.name)
        try:
            path.chmod(0o644)  # medulla may run as another user (system bus)
            await self._call("LoadScripts", "s", [str(path)], deadline)
        finally:
            path.unlink(missing_ok=True)
        await self._get_sensors(deadline)  # also the first heartbeat

    async def _wait_for_node(self, deadline: float, missing: type[DriverError]) -> int:
        """Poll GetNodesList until the node is listed; once medulla has answered without it,
        a later poll cut short by the deadline still means "not listed", not a timeout."""
        nodes: list[str] | None = None
        while nodes is None or time.monotonic() + 0.05 < deadline:
            if nodes is not None:
                await asyncio.sleep(0.05)
            try:
                nodes = (await self._call("GetNodesList", "", [], deadline, gone=missing))[0]
            except DriverTimeout:
                if nodes is None:
                    raise
                break
            if self.node in nodes:
                return (await self._call("GetNodeId", "s", [self.node], deadline))[0]
        raise missing(
            f"{self.url}: node {self.node!r} not on medulla's network "
            f"(nodes: {', '.join(nodes) or 'none'})"
        )

    async def _call(
        self, member: str, signature: str, body: list[Any], deadline: float | None, *,
        to: tuple[str, str, str] = (SERVICE, "/", INTERFACE),
        gone: type[DriverError] = DriverDisconnected,
    ) -> list[Any]:
        """One method call (no deadline: wait for ever); medulla gone -> ``gone``, refusal ->
        DriverProtocolError, no reply by ``deadline`` -> DriverTimeout."""
        bus = self._bus
        if bus is None or not bus.connected:
            self._forget("the bus connection was lost")
            raise gone(f"{self.url}: {member}: not connected to the {self._where()}")
        msg = Message(destination=to[0], path=to[1], interface=to[2], member=member,
                      signature=signature, body=body)
        try:
            if deadline is None:
                reply = await bus.call(msg)
            else:
                reply = await asyncio.wait_for(bus.call(msg),
                                               max(0.0, deadline - time.monotonic()))
        except TimeoutError:
            raise DriverTimeout(
                f"{self.url}: {member}: no reply within {self.timeout_s:g} s"
            ) from None
        except Exception as e:  # the connection broke under the call
            self._forget(f"the bus connection broke: {e!r}")
            raise gone(f"{self.url}: {member}: the {self._where()} went away: {e!r}") from e
        if reply.message_type is MessageType.ERROR:
            text = reply.body[0] if reply.body else reply.error_name
            if reply.error_name in _GONE_ERRORS:
                self._forget(f"{SERVICE} is gone ({text})")
                raise gone(f"{self.url}: {member}: {SERVICE} is not on the {self._where()} "
                           f"(is asebamedulla running?): {text}")
            raise DriverProtocolError(f"{self.url}: {member} {body!r} refused: {text}")
        return reply.body

    async def _get_sensors(self, deadline: float | None) -> list[int]:
        """One GetVariable of the packed array: checked, its heartbeat noted."""
        v = (await self._call("GetVariable", "ss", [self.node, SENSORS_VARIABLE], deadline))[0]
        if len(v) != SENSORS_LENGTH:
            raise DriverProtocolError(
                f"{self.url}: {SENSORS_VARIABLE} has {len(v)} values, expected {SENSORS_LENGTH}"
            )
        self._answered_at = time.monotonic()
        if v[BEAT_INDEX] != self._beat:
            self._beat, self._beat_at = v[BEAT_INDEX], self._answered_at
            if self._dead is not None:
                log.info("%s: node %r answers again", self.url, self.node)
                self._set_dead(None)
        return v

    async def _on_robot(
        self, op: Callable[[float], Awaitable[_T]], deadline: float | None = None
    ) -> _T:
        """Run ``op(deadline)`` with the program loaded; reload once if medulla refuses.

        Raises DriverDisconnected at once while the node is taken for dead, and as soon as it
        is if ``op`` is still waiting then.
        """
        deadline = time.monotonic() + self.timeout_s if deadline is None else deadline
        if self._dead is not None:
            raise DriverDisconnected(self._dead)
        task = asyncio.ensure_future(self._loaded_op(op, deadline))
        died = asyncio.ensure_future(self._died.wait())
        try:
            done, _ = await asyncio.wait({task, died}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            died.cancel()
            if not task.done():
                task.cancel()
        if task in done:
            return task.result()
        raise DriverDisconnected(self._dead or f"{self.url}: node {self.node!r} is dead")

    async def _loaded_op(self, op: Callable[[float], Awaitable[_T]], deadline: float) -> _T:
        await self._ensure_loaded(deadline, missing=DriverDisconnected)
        try:
            return await op(deadline)
        except DriverProtocolError:
            # A restarted medulla that we have not noticed yet knows neither event nor array.
            self._forget("medulla refused a call; reloading the program")
            await self._ensure_loaded(deadline, missing=DriverDisconnected)
            return await op(deadline)

    async def _send(self, deadline: float) -> None:
        self._last_sent = time.monotonic()
        await self._call("SendEventName", "san", [WHEELS_EVENT, list(self._held)], deadline)

    async def _command(self, targets: tuple[int, int]) -> None:
        deadline = time.monotonic() + self.timeout_s  # for the lock and the call together

        async def send(deadline: float) -> None:
            self._held = targets
            await self._send(deadline)

        try:  # the keep-alive may hold the lock, waiting for a hung medulla
            await asyncio.wait_for(self._lock.acquire(), max(0.0, deadline - time.monotonic()))
        except TimeoutError:
            raise DriverTimeout(
                f"{self.url}: SendEventName: no reply within {self.timeout_s:g} s "
                "(the keep-alive's wheels event is still waiting for one)"
            ) from None
        try:
            await self._on_robot(send, deadline)
        except DriverError:
            self._held = (0, 0)
            raise
        finally:
            self._lock.release()

    async def _keep_alive(self) -> None:
        period = self.watchdog_ms / 3000
        while True:
            due = self._last_sent + period
            now = time.monotonic()
            if now < due:
                await asyncio.sleep(due - now)
                continue
            if self._held == (0, 0) or self._owner is None:
                await asyncio.sleep(period)
                continue
            async with self._lock:
                if self._held == (0, 0) or self._owner is None:
                    continue
                try:
                    await self._send(time.monotonic() + self.timeout_s)
                except DriverError as e:  # e names the URL
                    log.warning("keep-alive failed, the robot will stop: %s", e)
                    self._held = (0, 0)

    # -- the dead node watcher ------------------------------------------------------------------
    def _set_dead(self, message: str | None) -> None:
        self._dead = message
        if message is None:
            self._died.clear()
        else:
            self._held = (0, 0)
            self._died.set()

    def _drop_beat_poll(self) -> None:
        poll, self._beat_poll = self._beat_poll, None
        if poll is not None and poll is not asyncio.current_task():
            poll.cancel()

    async def _beat_seen(self, within_s: float) -> bool:
        """Wait up to ``within_s`` for the watcher's heartbeat read; True if the beat is fresh.

        One read is outstanding at a time (a hung medulla or a dead node never answers it); a
        new one replaces it once it is a second old (five while the node is taken for dead).
        """
        now = time.monotonic()
        if self._beat_poll is None or now - self._beat_poll_at > (5.0 if self._dead else 1.0):
            self._drop_beat_poll()
            self._beat_poll = asyncio.get_running_loop().create_task(self._get_sensors(None))
            self._beat_poll.add_done_callback(self._beat_poll_done)
            self._beat_poll_at = now
        poll = self._beat_poll
        await asyncio.wait({poll}, timeout=max(0.0, within_s))
        if poll.done() and self._beat_poll is poll:
            self._beat_poll = None
        return time.monotonic() - self._beat_at < STALE_S

    def _beat_poll_done(self, poll: asyncio.Task[list[Any]]) -> None:
        error = None if poll.cancelled() else poll.exception()
        if isinstance(error, DriverProtocolError) and self._owner is not None:
            # The node lost the program (another one loaded, node rebooted): not dead.
            self._forget("the node refused the heartbeat read; the next call reloads the program")
        elif error is not None:
            log.debug("heartbeat read failed: %s", error)

    async def _node_is_dead(self) -> bool:
        """Whether medulla answers, twice, while the node does not (the beat read was sent
        before each answer, so medulla has passed it on). Twice, because a medulla that hangs
        again just after answering (SIGSTOP, starved of CPU) is not a dead node."""
        for _ in range(2):
            try:  # a hung medulla is not a dead node: calls then time out by themselves
                await self._call("GetNodesList", "", [], time.monotonic() + PROBE_S)
            except DriverError:
                return False
            if self._owner is None or await self._beat_seen(CONFIRM_S):
                return False
        return True

    async def _watch_node(self) -> None:
        """Take the node for dead when its heartbeat stops while medulla still answers."""
        while True:
            await asyncio.sleep(POLL_S / 4)
            now = time.monotonic()
            if self._owner is None or (now - self._answered_at < POLL_S
                                       and now - self._beat_at < STALE_S):
                continue  # not loaded (the next command reloads), or a read() saw the beat
            if await self._beat_seen(self._beat_at + STALE_S - now):
                continue
            if self._dead is not None or self._owner is None or not await self._node_is_dead():
                continue
            stale_s = time.monotonic() - self._beat_at
            log.debug("%s: no heartbeat for %.2f s; medulla answers", self.url, stale_s)
            self._set_dead(
                f"{self.url}: node {self.node!r} stopped answering: its heartbeat has not "
                f"advanced for {stale_s:.1f} s while medulla answers (robot off, its "
                "simulator killed or its program halted?)"
            )
