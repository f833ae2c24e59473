"""A private Aseba stack for tests and benches: dbus-daemon, headless asebaplayground, asebamedulla.

Every stack has its own directory, its own session bus and free TCP ports, so stacks never meet
each other or a medulla already running on the machine (which listens on 33333 by default).
:class:`Peer` is an independent raw D-Bus client (its own dbus-next connection on its own
thread) to watch the robot from outside the driver under test.

A missing component skips the test with what to install, or fails it when
``ROBOTCTL_REQUIRE_COMPONENTS=1`` (CI sets it).
"""

from __future__ import annotations

import asyncio
import os
import selectors
import shutil
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import quote

import pytest
from dbus_next import Message, MessageType
from dbus_next.aio import MessageBus

from tests.components import missing

LOCALE = "en_US.UTF-8"
NODE = "thymio-II"
SERVICE = "ch.epfl.mobots.Aseba"
INSTALL = (
    "apt-get install -y aseba dbus locales && "
    "sed -i 's/^# *en_US.UTF-8/en_US.UTF-8/' /etc/locale.gen && locale-gen"
)
PROGRAMS = ("dbus-daemon", "dbus-monitor", "asebaplayground", "asebamedulla")


def missing_components(*programs: str, locale: bool = True) -> list[str]:
    """Which of ``programs`` (default: all the stack uses) and the medulla locale are absent."""
    missing = [p for p in programs or PROGRAMS if shutil.which(p) is None]
    if locale:
        try:
            names = subprocess.run(["locale", "-a"], capture_output=True, text=True,
                                   timeout=10).stdout.split()
        except (OSError, subprocess.SubprocessError):
            names = []
        if not {"en_US.utf8", "en_US.UTF-8"} & set(names):
            missing.append(f"the {LOCALE} locale")
    return missing


def require_components(*programs: str, locale: bool = True) -> None:
    """Skip (or fail under ROBOTCTL_REQUIRE_COMPONENTS=1) when a component is missing."""
    absent = missing_components(*programs, locale=locale)
    if absent:
        missing(f"missing {', '.join(absent)}; install with: {INSTALL}")


def free_port() -> int:
    """A TCP port nothing listens on right now (bind port 0 and let the kernel choose)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _tcp_states(port: int) -> list[str]:
    """Kernel states (hex, as in /proc/net/tcp: 0A listen, 01 established, 08 close-wait...) of
    the sockets whose local port is ``port``; reading /proc means the server sees no client."""
    states = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            rows = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            fields = row.split()
            if int(fields[1].rsplit(":", 1)[1], 16) == port:
                states.append(fields[3])
    return states


def _stop(proc: subprocess.Popen[Any] | None, sig: int = signal.SIGTERM) -> None:
    if proc is None or proc.poll() is not None:
        return
    proc.send_signal(sig)
    try:
        proc.wait(5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)


def world_file(port: int, *, x: float = 55.0, y: float = 55.0, angle: float = 0.0,
               size: float = 110.4) -> str:
    """A playground world: one Thymio II (node ``thymio-II``) at (x, y) cm, heading ``angle``
    rad (0 faces +x), serving Aseba on TCP ``port``, in a ``size`` cm square walled arena."""
    return (
        "<!DOCTYPE aseba-playground>\n<aseba-playground>\n"
        '  <color name="wall" r="0.9" g="0.9" b="0.9" />\n'
        f'  <world w="{size}" h="{size}" color="wall" groundTexture=""/>\n'
        f'  <robot type="thymio2" x="{x}" y="{y}" port="{port}" angle="{angle}" '
        f'name="Thymio-II" nodeId="1"/>\n'
        "</aseba-playground>\n"
    )


class Peer:
    """A blocking raw D-Bus client on its own thread, independent of the driver under test."""

    def __init__(self, address: str, timeout_s: float = 5.0) -> None:
        self.timeout_s = timeout_s
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, daemon=True,
                                        name="aseba-peer")
        self._thread.start()
        try:
            self._bus: MessageBus = self._run(self._connect(address))
        except BaseException:
            self.close()
            raise

    @staticmethod
    async def _connect(address: str) -> MessageBus:
        return await MessageBus(bus_address=address).connect()  # made on the peer's loop

    def _run(self, coro: Any) -> Any:
        return asyncio.run_coroutine_threadsafe(coro, self._loop).result(self.timeout_s)

    def call(self, member: str, signature: str = "", body: tuple[Any, ...] = (), *,
             dbus: bool = False) -> list[Any]:
        """Call medulla's ``member`` (or the bus daemon's with ``dbus``); error replies raise."""
        dest, path, iface = (
            ("org.freedesktop.DBus", "/org/freedesktop/DBus", "org.freedesktop.DBus") if dbus
            else (SERVICE, "/", "ch.epfl.mobots.AsebaNetwork")
        )
        msg = Message(destination=dest, path=path, interface=iface, member=member,
                      signature=signature, body=list(body))
        reply = self._run(self._bus.call(msg))
        if reply.message_type is MessageType.ERROR:
            raise RuntimeError(f"{member}{body!r}: {reply.error_name}: {reply.body}")
        return reply.body

    @property
    def name(self) -> str:
        """This connection's unique bus name, e.g. ``:1.4``."""
        return self._bus.unique_name

    def get(self, name: str, node: str = NODE) -> list[int]:
        """One ``GetVariable`` round trip."""
        return self.call("GetVariable", "ss", (node, name))[0]

    def set(self, name: str, values: list[int], node: str = NODE) -> None:
        """One ``SetVariable`` round trip."""
        self.call("SetVariable", "ssan", (node, name, values))

    def has_medulla(self) -> bool:
        return self.call("NameHasOwner", "s", (SERVICE,), dbus=True)[0]

    def nodes(self) -> list[str]:
        return self.call("GetNodesList")[0] if self.has_medulla() else []

    def wait_until(self, what: str, predicate: Any, timeout_s: float = 10.0) -> None:
        """Poll ``predicate()`` every 20 ms until true; raise TimeoutError naming ``what``."""
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > deadline:
                raise TimeoutError(f"{what}: not within {timeout_s} s")
            time.sleep(0.02)

    def close(self) -> None:
        bus = getattr(self, "_bus", None)
        if bus is not None:
            self._loop.call_soon_threadsafe(bus.disconnect)
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(5)
        if not self._thread.is_alive():
            self._loop.close()


class AsebaStack:
    """dbus-daemon + asebaplayground + asebamedulla under ``root``; :meth:`close` ends them all."""

    def __init__(self, root: Path, **world: Any) -> None:
        self.root = root
        self.node_port = free_port()
        self.medulla_port = 0
        self.address = ""
        self._world = world
        self._dbus: subprocess.Popen[bytes] | None = None
        self._playground: subprocess.Popen[bytes] | None = None
        self.medulla: subprocess.Popen[bytes] | None = None
        self.peer: Peer | None = None
        self._env = {k: v for k, v in os.environ.items() if not k.startswith(("DBUS_", "LC_"))}
        self._env.update(HOME=str(root / "home"), XDG_RUNTIME_DIR=str(root / "run"),
                         LANG=LOCALE, LC_ALL=LOCALE, QT_QPA_PLATFORM="offscreen")

    @property
    def env(self) -> dict[str, str]:
        """The environment of the stack's processes (session bus included), for child processes."""
        return dict(self._env)

    def url(self, node: str = NODE, **options: object) -> str:
        """``thymio+dbus://session/<node>?address=<this stack's bus>&<options>``."""
        query = "".join(f"&{k}={v}" for k, v in options.items())
        return f"thymio+dbus://session/{node}?address={quote(self.address, safe=':/,=')}{query}"

    def start(self, timeout_s: float = 20.0) -> None:
        """Start the bus, the playground and medulla; wait until medulla lists the node."""
        deadline = time.monotonic() + timeout_s
        self.start_bus(timeout_s)
        self.start_playground(timeout_s=deadline - time.monotonic())
        self.start_medulla(timeout_s=deadline - time.monotonic())

    def start_playground(self, timeout_s: float = 10.0) -> None:
        """Start the playground (again) on the stack's node port; wait until it listens."""
        deadline = time.monotonic() + timeout_s
        world = self.root / "world.playground"
        world.write_text(world_file(self.node_port, **self._world))
        self._playground = self._spawn("playground", ["asebaplayground", str(world)])
        self._wait("asebaplayground listening on its TCP port", "playground",
                   lambda: "0A" in _tcp_states(self.node_port), deadline)

    def kill_playground(self) -> float:
        """SIGKILL the playground, its node dying mid-use; return ``time.monotonic()`` of the
        kill. Medulla keeps the node listed and keeps accepting commands for it."""
        proc, self._playground = self._playground, None
        proc.kill()
        killed = time.monotonic()
        proc.wait(5)
        return killed

    def start_bus(self, timeout_s: float = 10.0) -> None:
        """Start only the private session bus (and the peer on it)."""
        (self.root / "home").mkdir(parents=True, exist_ok=True)
        (self.root / "run").mkdir(mode=0o700, parents=True, exist_ok=True)
        with self._log("dbus") as err:
            self._dbus = subprocess.Popen(
                ["dbus-daemon", "--session", "--nofork", "--print-address=1",
                 f"--address=unix:path={self.root / 'bus'}"],
                stdout=subprocess.PIPE, stderr=err, env=self._env, start_new_session=True,
            )
        self.address = self._read_address(time.monotonic() + timeout_s)
        self._env["DBUS_SESSION_BUS_ADDRESS"] = self.address
        self.peer = Peer(self.address)

    def start_medulla(self, *, wait_node: bool = True, timeout_s: float = 15.0) -> None:
        """Start asebamedulla on a new free port; wait for its D-Bus name (and the node)."""
        deadline = time.monotonic() + timeout_s
        self.medulla_port = free_port()
        self.medulla = self._spawn("medulla", [
            "asebamedulla", "-p", str(self.medulla_port), f"tcp:localhost;{self.node_port}",
        ])
        self._wait(f"{SERVICE} on the bus", "medulla", self.peer.has_medulla, deadline)
        if wait_node:
            self._wait(f"node {NODE} on medulla", "medulla", lambda: NODE in self.peer.nodes(),
                       deadline)

    def stop_medulla(self, sig: int = signal.SIGTERM) -> None:
        """End medulla; wait until its D-Bus name is gone and the playground closed its side.

        The playground can crash (SIGSEGV in its Dashel glue) when a new client connects
        before it has processed the old one's disconnection, so a restart waits for that.
        """
        _stop(self.medulla, sig)
        self.medulla = None
        self.peer.wait_until(f"{SERVICE} gone", lambda: not self.peer.has_medulla(), 5.0)
        self.peer.wait_until(
            "the playground closing medulla's connection",
            lambda: not {"01", "08", "09"} & set(_tcp_states(self.node_port)), 5.0,
        )

    def close(self) -> None:
        try:
            _stop(self.medulla)
            _stop(self._playground)
            if self.peer is not None:
                self.peer.close()
        finally:
            _stop(self._dbus)
            if self._dbus is not None and self._dbus.stdout is not None:
                self._dbus.stdout.close()

    def log(self, name: str) -> str:
        """The tail of one process's log (``dbus``, ``playground``, ``medulla``)."""
        path = self.root / f"{name}.log"
        return path.read_text(errors="replace")[-2000:] if path.exists() else ""

    def _log(self, name: str) -> Any:
        return open(self.root / f"{name}.log", "ab")  # noqa: SIM115 (the child keeps it)

    def _spawn(self, name: str, argv: list[str]) -> subprocess.Popen[bytes]:
        with self._log(name) as out:
            return subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, env=self._env,
                                    cwd=self.root, start_new_session=True)

    def _read_address(self, deadline: float) -> str:
        with selectors.DefaultSelector() as sel:
            sel.register(self._dbus.stdout, selectors.EVENT_READ)
            if not sel.select(max(0.0, deadline - time.monotonic())):
                raise TimeoutError(f"dbus-daemon printed no address; log: {self.log('dbus')}")
        address = self._dbus.stdout.readline().decode().strip()
        if not address:
            raise RuntimeError(f"dbus-daemon did not start; log: {self.log('dbus')}")
        return address

    def _wait(self, what: str, name: str, ready: Any, deadline: float) -> None:
        proc = self.medulla if name == "medulla" else self._playground
        while not ready():
            if proc.poll() is not None:
                raise RuntimeError(
                    f"{name} exited ({proc.returncode}) before {what}; log: {self.log(name)}"
                )
            if time.monotonic() > deadline:
                raise TimeoutError(f"{what}: not ready in time")
            time.sleep(0.05)


@dataclass(frozen=True)
class Call:
    """One method call dbus-monitor saw: who called, which member, the arguments as printed."""

    sender: str
    member: str
    args: tuple[str, ...]


class CallMonitor:
    """``dbus-monitor`` on a stack's bus, recording every call to medulla's interface."""

    def __init__(self, stack: AsebaStack, timeout_s: float = 5.0) -> None:
        self.path = stack.root / f"monitor-{time.monotonic_ns()}.log"
        self.timeout_s = timeout_s
        rule = "type='method_call',interface='ch.epfl.mobots.AsebaNetwork'"
        with open(self.path, "wb") as out:
            self._proc = subprocess.Popen(["dbus-monitor", "--address", stack.address, rule],
                                          stdout=out, stderr=subprocess.STDOUT,
                                          start_new_session=True)
        # dbus-monitor prints NameLost once it has turned into a monitor.
        self._wait(lambda: "member=NameLost" in self.path.read_text())

    def calls(self) -> list[Call]:
        calls: list[Call] = []
        for line in self.path.read_text().splitlines():
            if line.startswith("method call "):
                fields = dict(f.split("=", 1) for f in line.replace(";", "").split() if "=" in f)
                calls.append(Call(fields["sender"], fields["member"], ()))
            elif line.startswith("   ") and calls:
                last = calls[-1]
                calls[-1] = Call(last.sender, last.member, (*last.args, line.strip()))
        return calls

    def wait_for(self, sender: str, member: str, count: int) -> list[Call]:
        """Wait until ``sender`` has called ``member`` ``count`` times; return every call."""
        def seen() -> bool:
            return sum(c.sender == sender and c.member == member for c in self.calls()) >= count
        self._wait(seen)
        return self.calls()

    def _wait(self, predicate: Any) -> None:
        deadline = time.monotonic() + self.timeout_s
        while not predicate():
            if self._proc.poll() is not None or time.monotonic() > deadline:
                raise TimeoutError(f"dbus-monitor: {self.path.read_text()[-500:]}")
            time.sleep(0.02)

    def close(self) -> None:
        _stop(self._proc)

    def __enter__(self) -> CallMonitor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@contextmanager
def running_stack(root: Path, **world: Any) -> Iterator[AsebaStack]:
    """Start a stack under ``root`` (world options as :func:`world_file`), end it on exit."""
    require_components()
    stack = AsebaStack(root, **world)
    try:
        stack.start()
        yield stack
    finally:
        stack.close()


@pytest.fixture(scope="module")
def shared_stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[AsebaStack]:
    """One stack per test module: the robot alone in the middle of an empty arena."""
    with running_stack(tmp_path_factory.mktemp("aseba")) as stack:
        yield stack
