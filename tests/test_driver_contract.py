"""One Driver contract, run against every link (see drivers/base.py and docs/design.md).

Five links, each watched from the robot's side rather than through the driver under test:

* ``sim``: the simulator (``sim://centre?seed=0``) and its ``commands`` log;
* ``thymio+dbus``: the Thymio through a real asebamedulla and headless playground
  (tests/aseba_stack.py): motor targets read by an independent D-Bus client, wheel events
  counted by dbus-monitor;
* ``thymio+serial``: the playground's robot through a real pseudo-terminal bridged to its TCP
  port, ``thymio+tcp``: the same robot through a TCP tap (tests/aseba_tap.py); the tap reads
  the motor targets with its own requests and counts the wheel events;
* ``khepera+serial``: the Khepera II emulator on a real pty (tests/khepera_emulator.py) and the
  command lines it received.

The Thymio links also promise the on-robot dead-man: a ``robotctl drive`` SIGKILLed mid-drive
leaves a robot that stops by itself within a second. Every real link promises reconnection: a
link lost mid-drive (medulla ended, the cable pulled) fails the driver's calls with a
DriverError within seconds, its close() stays safe, and a new driver drives once the robot is
back (what ``robotctl run`` does with its back-off).

Every case starts the components it needs; a missing aseba component skips the Thymio cases
(fails them under ROBOTCTL_REQUIRE_COMPONENTS=1). Commands spin the robot on the spot, so the
Thymios shared by this module stay in the middle of their arenas.
"""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import time
from abc import ABC, abstractmethod
from collections.abc import Iterator
from pathlib import Path

import pytest

from drivers import Driver, DriverError, Sensors, open_driver
from tests.aseba_stack import (
    AsebaStack,
    CallMonitor,
    require_components,
    shared_stack,  # noqa: F401 (a fixture)
)
from tests.aseba_tap import Playground, Tap
from tests.khepera_emulator import KheperaEmulator

REPO = Path(__file__).resolve().parents[1]
BAD_COMMANDS = [(1.5, 0.0), (math.nan, 0.0), (-1.01, 0.0), (0.0, 1.5)]


class Link(ABC):
    """A robot link under test: opens drivers and watches the robot they drive."""

    name = ""
    # Sensors field -> expected length (None: the field must be None, 0: empty); fields not
    # named are not part of this link's contract.
    fields: dict[str, int | None] = {}

    def __init__(self) -> None:
        self.opened: list[Driver] = []

    def open(self) -> Driver:
        driver = self._open()
        self.opened.append(driver)
        return driver

    @abstractmethod
    def _open(self) -> Driver: ...

    @abstractmethod
    def motors(self) -> tuple[float, float]:
        """The wheel speeds the robot was last told, normalised, as the robot side has them."""

    @abstractmethod
    def sent(self) -> int:
        """How many wheel commands have reached the robot so far."""

    def close(self) -> None:
        for driver in self.opened:
            driver.close()

    def drive_url(self) -> str:
        """A URL for a ``robotctl drive`` child process (links with a dead-man only)."""
        raise NotImplementedError

    def lose(self) -> None:
        """Take the link away from the drivers open on it (real links only)."""
        raise NotImplementedError

    def restore(self) -> None:
        """Bring the robot back, as a re-plugged cable or a restarted medulla would."""
        raise NotImplementedError

    env: dict[str, str] = {}


class SimLink(Link):
    name = "sim"
    fields = {"odometry": 3}

    def _open(self) -> Driver:
        return open_driver("sim://centre?seed=0")

    def motors(self) -> tuple[float, float]:
        commands = self.opened[-1].commands  # type: ignore[attr-defined]
        return commands[-1][1:] if commands else (0.0, 0.0)

    def sent(self) -> int:
        return len(self.opened[-1].commands)  # type: ignore[attr-defined]


class ThymioLink(Link):
    name = "thymio+dbus"
    fields = {"proximity": 7, "ground": 2, "acceleration": 3, "ambient": 0, "odometry": None}

    def __init__(self, stack: AsebaStack) -> None:
        super().__init__()
        self.stack = stack
        self.monitor = CallMonitor(stack)
        self.pings = 0

    def _open(self) -> Driver:
        return open_driver(self.stack.url(max_speed=500))

    def drive_url(self) -> str:
        self.env = self.stack.env
        return self.stack.url(watchdog_ms=500)

    def motors(self) -> tuple[float, float]:
        get = self.stack.peer.get
        return get("motor.left.target")[0] / 500, get("motor.right.target")[0] / 500

    def sent(self) -> int:
        # A ping from the peer, seen by the monitor, marks "now": every call the driver
        # finished before it is in the log before the ping.
        peer = self.stack.peer
        peer.call("PingNetwork")
        self.pings += 1
        calls = self.monitor.wait_for(peer.name, "PingNetwork", self.pings)
        last = max(i for i, c in enumerate(calls)
                   if c.sender == peer.name and c.member == "PingNetwork")
        return sum(c.member == "SendEventName" for c in calls[:last])

    def lose(self) -> None:
        self.stack.stop_medulla()

    def restore(self) -> None:
        self.stack.start_medulla()

    def close(self) -> None:
        try:
            super().close()
        finally:
            if self.stack.medulla is None or self.stack.medulla.poll() is not None:
                self.stack.start_medulla()  # the module's shared stack, as it was
            self.monitor.close()


class DirectLink(Link):
    """``thymio+serial`` (mode ``pty``) or ``thymio+tcp`` (mode ``tcp``) through a tap."""

    fields = ThymioLink.fields

    def __init__(self, playground: Playground, mode: str) -> None:
        super().__init__()
        self.name = "thymio+serial" if mode == "pty" else "thymio+tcp"
        self.playground, self.mode = playground, mode
        self.tap = Tap(playground, mode=mode)

    def lose(self) -> None:
        self.tap.cut()

    def restore(self) -> None:  # a re-plugged cable: a new device node or port
        self.tap.close()
        self.tap = Tap(self.playground, mode=self.mode)

    def _open(self) -> Driver:
        return open_driver(self.tap.url(max_speed=500))

    def drive_url(self) -> str:
        return self.tap.url(watchdog_ms=500)

    def motors(self) -> tuple[float, float]:
        return self.tap.motors(500)

    def sent(self) -> int:
        return len(self.tap.events())

    def close(self) -> None:
        try:
            super().close()
        finally:
            self.tap.close()


@pytest.fixture
def playground(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Playground]:
    """A headless playground (no medulla) of the test's own: one that a previous client left
    hung or crashed (its Dashel glue can, on a loaded machine) takes no other test with it."""
    made = Playground(tmp_path_factory.mktemp("playground"))
    try:
        yield made
    finally:
        made.close()


def make_link(request: pytest.FixtureRequest, name: str) -> Link:
    if name == "sim":
        return SimLink()
    if name == "thymio+dbus":
        require_components()
        return ThymioLink(request.getfixturevalue("shared_stack"))
    if name in ("thymio+serial", "thymio+tcp"):
        return DirectLink(request.getfixturevalue("playground"),
                          "pty" if name == "thymio+serial" else "tcp")
    return KheperaLink()


class KheperaLink(Link):
    name = "khepera"
    fields = {"proximity": 8, "ambient": 8, "odometry": 3, "ground": 0, "acceleration": 0}

    def __init__(self) -> None:
        super().__init__()
        self.emu = KheperaEmulator(proximity=(5,) * 8)

    def _open(self) -> Driver:
        return open_driver(self.emu.url(max_speed=10))

    def motors(self) -> tuple[float, float]:
        left, right = self.emu.speeds
        return left / 10, right / 10

    def sent(self) -> int:
        return len(self.emu.lines("D"))

    def lose(self) -> None:
        self.emu.hang_up()

    def restore(self) -> None:  # a re-plugged cable: a new device node
        self.emu.close()
        self.emu = KheperaEmulator(proximity=(5,) * 8)

    def close(self) -> None:
        try:
            super().close()
        finally:
            self.emu.close()


LINKS = ["sim", "thymio+dbus", "thymio+serial", "thymio+tcp", "khepera+serial"]
DEAD_MAN_LINKS = ["thymio+dbus", "thymio+serial", "thymio+tcp"]


@pytest.fixture(params=LINKS)
def link(request: pytest.FixtureRequest) -> Iterator[Link]:
    made = make_link(request, request.param)
    try:
        yield made
    finally:
        made.close()


def test_close_stops_the_motors(link: Link) -> None:
    driver = link.open()
    driver.set_wheels(0.4, -0.4)
    assert link.motors() == pytest.approx((0.4, -0.4))
    driver.close()
    assert driver.closed
    assert link.motors() == (0.0, 0.0)  # at once: not the Thymio's own dead-man timer


def test_close_twice_is_safe_and_sends_nothing_more(link: Link) -> None:
    driver = link.open()
    driver.set_wheels(-0.2, 0.2)
    driver.close()
    sent = link.sent()
    driver.close()
    assert driver.closed and link.sent() == sent
    assert link.motors() == (0.0, 0.0)


@pytest.mark.parametrize("bad", BAD_COMMANDS, ids=["1.5", "nan", "-1.01", "right-1.5"])
def test_out_of_range_commands_raise_and_send_nothing(
    link: Link, bad: tuple[float, float]
) -> None:
    driver = link.open()
    driver.stop()
    sent = link.sent()
    with pytest.raises(ValueError, match="wheel speed must be in"):
        driver.set_wheels(*bad)
    assert link.sent() == sent
    assert link.motors() == (0.0, 0.0)


def test_use_after_close_raises_driver_error(link: Link) -> None:
    driver = link.open()
    driver.close()
    sent = link.sent()
    for call in (driver.read, driver.stop, lambda: driver.set_wheels(0.1, 0.1)):
        with pytest.raises(DriverError, match="closed"):
            call()
    assert link.sent() == sent


def test_read_returns_the_sensors_of_the_link(link: Link) -> None:
    driver = link.open()
    driver.set_wheels(0.3, -0.3)
    readings = [driver.read(), driver.read()]
    for s in readings:
        assert isinstance(s, Sensors)
        assert math.isfinite(s.time_s)
        assert len(s.wheel_speeds) == 2 and all(math.isfinite(v) for v in s.wheel_speeds)
        for name, length in link.fields.items():
            value = getattr(s, name)
            if length is None:
                assert value is None, name
            else:
                assert value is not None and len(value) == length, (name, value)
                assert all(isinstance(v, float) and math.isfinite(v) for v in value), name
    assert readings[0].time_s <= readings[1].time_s


def test_the_context_manager_stops_the_motors_on_an_exception(link: Link) -> None:
    with pytest.raises(RuntimeError, match="boom"), link.open() as driver:
        driver.set_wheels(-0.3, 0.3)
        assert link.motors() == pytest.approx((-0.3, 0.3))
        raise RuntimeError("boom")
    assert driver.closed
    assert link.motors() == (0.0, 0.0)


@pytest.fixture(params=DEAD_MAN_LINKS)
def dead_man_link(request: pytest.FixtureRequest) -> Iterator[Link]:
    made = make_link(request, request.param)
    try:
        yield made
    finally:
        made.close()


def test_a_killed_drive_leaves_a_robot_that_stops_by_itself(dead_man_link: Link) -> None:
    link = dead_man_link
    url = link.drive_url()
    child = subprocess.Popen(
        [sys.executable, "-m", "robotctl.cli", "drive", "--driver", url,
         "--left", "0.4", "--right", "-0.4", "--seconds", "30"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**link.env, "PYTHONPATH": str(REPO)} if link.env else None, cwd=REPO,
    )
    try:
        deadline = time.monotonic() + 15
        while link.motors() != pytest.approx((0.4, -0.4)):
            assert child.poll() is None, child.communicate()
            assert time.monotonic() < deadline, "the robot never drove"
            time.sleep(0.05)
        time.sleep(1.0)  # it keeps driving while the process lives (its resends, keep-alive)
        assert link.motors() == pytest.approx((0.4, -0.4))
        child.send_signal(signal.SIGKILL)
        killed = time.monotonic()
        while link.motors() != (0.0, 0.0):
            assert time.monotonic() - killed < 5, "the robot never stopped"
        assert time.monotonic() - killed < 1.0
    finally:
        child.kill()
        child.communicate()


LOSABLE_LINKS = ["thymio+dbus", "thymio+serial", "thymio+tcp", "khepera+serial"]


@pytest.fixture(params=LOSABLE_LINKS)
def losable_link(request: pytest.FixtureRequest) -> Iterator[Link]:
    made = make_link(request, request.param)
    try:
        yield made
    finally:
        made.close()


def test_a_lost_link_fails_the_driver_and_a_new_one_drives_once_the_robot_is_back(
    losable_link: Link,
) -> None:
    link = losable_link
    driver = link.open()
    driver.set_wheels(0.2, -0.2)
    assert link.motors() == pytest.approx((0.2, -0.2))
    link.lose()
    lost = time.monotonic()
    with pytest.raises(DriverError):
        while time.monotonic() - lost < 10:
            driver.read()
            driver.set_wheels(0.2, -0.2)
            time.sleep(0.05)
    assert time.monotonic() - lost < 5.0, "the lost link went unnoticed"
    driver.close()  # safe on a lost link
    assert driver.closed
    link.restore()
    again = link.open()
    again.set_wheels(-0.2, 0.2)
    assert link.motors() == pytest.approx((-0.2, 0.2))
    again.close()
    assert link.motors() == (0.0, 0.0)
