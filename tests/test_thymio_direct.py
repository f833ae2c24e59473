"""thymio+serial and thymio+tcp against a real headless asebaplayground (tests/aseba_tap.py).

``thymio+tcp`` straight to the playground's port, and both links through the tap (a real pty
bridged to the playground for serial), which watches the robot and spoils the line: noise, lost
replies, a cut cable. The commands ``robotctl sensors`` and ``robotctl drive`` run as real
processes. A missing playground skips these tests, or fails them under
ROBOTCTL_REQUIRE_COMPONENTS=1.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from drivers import DriverError, open_driver
from drivers.aseba import AsebaLink, NodeFault
from drivers.thymio_direct import TcpTransport, ThymioDirectDriver
from robotctl.errors import ConfigError, DriverDisconnected, DriverNotFound
from tests.aseba_tap import Playground, Tap

REPO = Path(__file__).resolve().parents[1]


def robotctl(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "robotctl.cli", *args], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def stderr_timed(child: subprocess.Popen[str], timeout_s: float) -> tuple[str, float | None]:
    """``child``'s whole stderr once it exits, and when its first error line arrived
    (monotonic; None if none did): what a user watching the terminal sees, and when."""
    first: list[float] = []
    lines: list[str] = []

    def read() -> None:
        for line in child.stderr:
            lines.append(line)
            if not first and "error:" in line:
                first.append(time.monotonic())

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    child.wait(timeout_s)
    reader.join(timeout_s)
    return "".join(lines), first[0] if first else None


def one_error_line(err: str, command: str) -> str:
    assert "Traceback" not in err, err
    errors = [line for line in err.splitlines() if "error:" in line]
    assert len(errors) == 1 and errors[0] == err.splitlines()[-1], err
    assert errors[0].startswith(f"robotctl {command}: error: ")
    return errors[0]


@pytest.fixture
def playground(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Playground]:
    """A playground of the test's own: one that a previous client left hung or crashed (its
    Dashel glue can, on a loaded machine) takes no other test with it."""
    made = Playground(tmp_path_factory.mktemp("playground"))
    try:
        yield made
    finally:
        made.close()


@pytest.fixture(params=["pty", "tcp"])
def tap(request: pytest.FixtureRequest, playground: Playground) -> Iterator[Tap]:
    made = Tap(playground, mode=request.param)
    try:
        yield made
    finally:
        made.close()


# -- URLs, missing things (no components) -------------------------------------------------------
@pytest.mark.parametrize("url, needle", [
    ("thymio+serial://", "device path"),
    ("thymio+serial://host/dev/ttyACM0", "three slashes"),
    ("thymio+tcp://", "host:port"),
    ("thymio+tcp://localhost:http", "port must be a number"),
    ("thymio+tcp://localhost:70000", "port must be in"),
    ("thymio+tcp://localhost:33333?speed=3", "unknown option(s) speed"),
    ("thymio+serial:///dev/ttyACM0?watchdog_ms=50", "watchdog_ms"),
    ("thymio+serial:///dev/ttyACM0?node=x", "node must be an integer"),
    ("thymio+tcp://localhost?max_speed=501", "max_speed"),
])
def test_bad_urls_are_one_line_config_errors(url: str, needle: str) -> None:
    with pytest.raises(ConfigError) as info:
        open_driver(url)
    assert needle in str(info.value) and url in str(info.value) and "\n" not in str(info.value)


def test_missing_device_and_refused_connection_name_the_port(tmp_path: Path) -> None:
    with pytest.raises(DriverNotFound, match=str(tmp_path / "ttyACM9")):
        open_driver(f"thymio+serial://{tmp_path / 'ttyACM9'}")
    with pytest.raises(DriverNotFound, match="127.0.0.1:1: cannot connect"):
        open_driver("thymio+tcp://127.0.0.1:1")


# -- straight to the playground's TCP port -------------------------------------------------
def test_tcp_straight_to_the_playground_reads_every_sensor_in_one_request(
    playground: Playground,
) -> None:
    playground.wait_no_client()
    with open_driver(playground.url()) as drv:
        assert isinstance(drv, ThymioDirectDriver)
        assert drv.description.protocol == 5 and drv.layout.block == 74  # the playground's
        before = drv._link.received
        s = drv.read()
        assert drv._link.received - before == 1  # one VARIABLES reply: one round trip
        assert (len(s.proximity), len(s.ground), len(s.acceleration)) == (7, 2, 3)
        assert s.proximity == (0.0,) * 7 and min(s.ground) > 500  # the white floor
        drv.set_wheels(0.4, -0.4)
        deadline = time.monotonic() + 5
        while (s := drv.read()).wheel_speeds != pytest.approx((0.4, -0.4), abs=0.05):
            assert time.monotonic() < deadline, s  # measured by the robot: signs are right


def test_robot_drives_to_the_wall_and_back(tmp_path: Path) -> None:
    pg = Playground(tmp_path, x=85.0, y=55.0, angle=0.0)  # 20 cm from the +x wall, facing it
    try:
        with open_driver(pg.url()) as drv:
            assert drv.read().proximity == (0.0,) * 7
            drv.set_wheels(0.5, 0.5)
            deadline = time.monotonic() + 10
            while (s := drv.read()).proximity[2] < 3000:  # the front sensor sees the wall
                assert time.monotonic() < deadline, f"never reached the wall: {s}"
            assert s.proximity[5:] == (0.0, 0.0)
            drv.set_wheels(-0.5, -0.5)
            deadline = time.monotonic() + 10
            while max((s := drv.read()).proximity[:5]) > 0:
                assert time.monotonic() < deadline, f"never backed away: {s}"
    finally:
        pg.close()


def test_robotctl_sensors_and_drive_straight_to_the_playground(playground: Playground) -> None:
    playground.wait_no_client()
    child = robotctl("sensors", "--driver", playground.url(), "--json", "--seconds", "1",
                     "--rate", "10")
    out, err = child.communicate(timeout=30)
    assert child.returncode == 0, err
    readings = [json.loads(line) for line in out.splitlines()]
    assert len(readings) >= 5 and all(len(r["proximity"]) == 7 for r in readings)
    playground.wait_no_client()
    child = robotctl("drive", "--driver", playground.url(), "--left", "0.3", "--right", "-0.3",
                     "--seconds", "1")
    out, err = child.communicate(timeout=30)
    assert child.returncode == 0, err
    assert "stopped" in out
    playground.wait_no_client()
    with open_driver(playground.url()) as drv:  # the targets as the robot has them
        assert drv._link.get_variables(drv.node, drv.layout.targets, 2, timeout_s=2) == (0, 0)


def test_sigkill_straight_to_the_playground_stops_the_robot_by_itself(
    playground: Playground,
) -> None:
    playground.wait_no_client()
    child = robotctl("drive", "--driver", playground.url(watchdog_ms=500), "--left", "0.3",
                     "--right", "0.3", "--seconds", "30")
    try:
        time.sleep(2.5)  # opened and driving
        assert child.poll() is None, child.communicate()
        child.send_signal(signal.SIGKILL)
        killed = time.monotonic()
        child.wait(5)
        playground.wait_no_client()
        # a bare protocol client, not a driver (opening a driver zeroes the targets)
        link = AsebaLink(TcpTransport("127.0.0.1", playground.port, 2.0))
        try:
            assert link.list_nodes(2.0) == {1: 5}
            seen = []
            while (targets := link.get_variables(1, 57, 2, timeout_s=2)) != (0, 0):
                seen.append(targets)
                assert time.monotonic() - killed < 5, "the robot never stopped"
            stopped_after = time.monotonic() - killed
        finally:
            link.close()
    finally:
        child.kill()
        child.communicate()
    assert stopped_after < 1.0, (stopped_after, seen)


# -- through the tap: serial on a real pty, TCP --------------------------------------------------
def test_robotctl_sensors_and_drive_through_the_tap(tap: Tap) -> None:
    child = robotctl("sensors", "--driver", tap.url(), "--json", "--seconds", "1")
    out, err = child.communicate(timeout=30)
    assert child.returncode == 0, err
    assert all(len(json.loads(line)["proximity"]) == 7 for line in out.splitlines())
    child = robotctl("drive", "--driver", tap.url(), "--left", "0.5", "--right", "-0.25",
                     "--seconds", "1")
    seen = set()
    while child.poll() is None:
        seen.add(tap.motors())
    out, err = child.communicate(timeout=30)
    assert child.returncode == 0, err
    assert (0.5, -0.25) in seen  # left and right as told
    assert tap.motors() == (0.0, 0.0)


def test_a_cut_link_mid_drive_fails_in_one_line_naming_the_port(tap: Tap) -> None:
    child = robotctl("drive", "--driver", tap.url(), "--left", "0.3", "--right", "0.3",
                     "--seconds", "30")
    try:
        deadline = time.monotonic() + 15
        while tap.motors() != (0.3, 0.3):
            assert child.poll() is None and time.monotonic() < deadline, child.communicate()
        cut = tap.cut()
        out, err = child.communicate(timeout=10)
        failed_after = time.monotonic() - cut
    finally:
        child.kill()
        child.communicate()
    assert child.returncode == 1, (out, err)
    assert failed_after < 2.0
    line = one_error_line(err, "drive")
    assert tap.where in line and line.count(tap.where) == 1
    deadline = time.monotonic() + 1.0
    while tap.motors() != (0.0, 0.0):  # the robot's own program stopped it
        assert time.monotonic() < deadline


def test_line_noise_and_lost_replies_cost_no_traceback_and_the_robot_ends_stopped(
    tap: Tap,
) -> None:
    child = robotctl("sensors", "--driver", tap.url(), "--json", "--seconds", "3",
                     "--rate", "20")
    for i in range(25):
        tap.noise(bytes(range(7, 40)) + b"\x05\x00\x01\x00")  # a fake header's start too
        if i % 4 == 0 and not tap.dropping():
            tap.drop_replies(1)  # a lost reply every 0.4 s (one at a time on a slow machine)
        time.sleep(0.1)
    out, err = child.communicate(timeout=30)
    assert child.returncode == 0, err
    assert "Traceback" not in err
    assert len(out.splitlines()) >= 20
    child = robotctl("drive", "--driver", tap.url(), "--left", "0.2", "--right", "-0.2",
                     "--seconds", "1.5")
    while child.poll() is None:
        tap.noise(b"\xff\xfe\x00\x90\x01")
        if not tap.dropping():  # the last loss has happened: a slow machine is not starved
            tap.drop_replies(1)
        time.sleep(0.3)
    out, err = child.communicate(timeout=30)
    assert child.returncode == 0, err
    assert tap.motors() == (0.0, 0.0)


def test_a_killed_playground_fails_a_drive_in_one_line_within_two_seconds(tmp_path: Path
                                                                          ) -> None:
    pg = Playground(tmp_path)
    try:
        child = robotctl("drive", "--driver", pg.url(), "--left", "0.3", "--right", "0.3",
                         "--seconds", "30")
        time.sleep(2.0)
        assert child.poll() is None, child.communicate()
        killed = pg.kill()
        err, said_at = stderr_timed(child, 10)
    finally:
        child.kill()
        child.communicate()
        pg.close()
    assert child.returncode == 1, err
    assert said_at is not None and said_at - killed < 2.0, "the error line came late"
    assert f"127.0.0.1:{pg.port}" in one_error_line(err, "drive")


def test_a_silent_node_is_dead_within_a_second_and_revives(tmp_path: Path) -> None:
    pg = Playground(tmp_path)
    try:
        with open_driver(pg.url(timeout_s=5, dead_s=0.8)) as drv:  # the default
            drv.set_wheels(0.2, -0.2)
            time.sleep(0.3)
            pg.pause(True)
            paused = time.monotonic()
            try:
                with pytest.raises(DriverDisconnected, match="stopped answering") as info:
                    while True:
                        drv.set_wheels(0.2, -0.2)
                        time.sleep(0.05)
                assert time.monotonic() - paused < 1.0
                assert f"127.0.0.1:{pg.port}" in str(info.value)
            finally:
                pg.pause(False)
            deadline = time.monotonic() + 3
            while repr(drv).endswith(" dead>"):  # its state, not the URL's dead_s
                assert time.monotonic() < deadline, "never answered again"
                time.sleep(0.05)
            drv.set_wheels(0.1, 0.1)
            assert drv.read().time_s > paused
    finally:
        pg.close()


def test_a_fault_is_reported_then_the_program_reloaded(playground: Playground) -> None:
    playground.wait_no_client()
    with open_driver(playground.url()) as drv:
        assert isinstance(drv, ThymioDirectDriver)
        # a handler that divides by zero, loaded over ours: the VM halts and says so
        from drivers.aseba import RUN
        from drivers.aseba_program import Assembler
        a = Assembler()
        a.handler(0xFFFF, lambda a: (a.push(1), a.push(0), a.op("/"), a.store(drv.layout.block)))
        drv._link.set_bytecode(drv.node, a.words())
        drv._link.send(RUN, [drv.node])
        deadline = time.monotonic() + 3
        with pytest.raises(NodeFault, match="division by zero") as info:
            while time.monotonic() < deadline:
                drv.read()
                time.sleep(0.05)
        assert f"127.0.0.1:{playground.port}" in str(info.value) and "node 1" in str(info.value)
        deadline = time.monotonic() + 3
        while drv.loads < 2:
            assert time.monotonic() < deadline, "the program was not reloaded"
            time.sleep(0.05)
        drv.set_wheels(0.2, 0.2)
        assert drv.read().time_s > 0
        assert isinstance(info.value, DriverError)
