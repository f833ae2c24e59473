"""drivers.thymio_dbus: URL parsing and scaling, then the real stack (dbus-daemon, a headless
asebaplayground and asebamedulla, see tests/aseba_stack.py): commands, sensing, the on-robot
dead-man timer, medulla restarts and hangs, a node that dies (its playground killed), missing
bus / service / node, and error messages that name the URL once.

The stack is observed through an independent D-Bus connection (``stack.peer``) and dbus-monitor.
A missing component skips these tests, or fails them under ROBOTCTL_REQUIRE_COMPONENTS=1.
"""

from __future__ import annotations

import asyncio
import logging
import math
import os
import selectors
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

from drivers import DriverError, DriverURL, open_driver, thymio_dbus
from drivers.thymio_dbus import (
    BEAT_INDEX,
    BEAT_MS,
    SENSORS_VARIABLE,
    ThymioOptions,
    parse_url,
    render_script,
    to_thymio_units,
)
from robotctl.errors import (
    ConfigError,
    DriverDisconnected,
    DriverNotFound,
    DriverProtocolError,
    DriverTimeout,
)
from tests.aseba_stack import (
    NODE,
    SERVICE,
    AsebaStack,
    CallMonitor,
    require_components,
    running_stack,
    shared_stack,  # noqa: F401 (a fixture)
)

REPO = Path(__file__).resolve().parents[1]


def target(stack: AsebaStack) -> tuple[int, int]:
    """motor.left/right.target as the robot has them, read through the peer connection."""
    return stack.peer.get("motor.left.target")[0], stack.peer.get("motor.right.target")[0]


# -- URL parsing and scaling (no components) -------------------------------------------------
def test_parse_url_defaults() -> None:
    assert parse_url(DriverURL.parse("thymio+dbus://session/thymio-II")) == ThymioOptions(
        node="thymio-II", system_bus=False, address=None, max_speed=500, watchdog_ms=500,
        timeout_s=2.0,
    )


def test_parse_url_options() -> None:
    url = DriverURL.parse(
        "thymio+dbus://system/robot1?address=unix:path=/run/x,guid=1"
        "&max_speed=300&watchdog_ms=250&timeout_s=0.5"
    )
    assert parse_url(url) == ThymioOptions(
        node="robot1", system_bus=True, address="unix:path=/run/x,guid=1", max_speed=300,
        watchdog_ms=250, timeout_s=0.5,
    )


@pytest.mark.parametrize("url, needle", [
    ("thymio+dbus://bogus/thymio-II", "'session' or 'system'"),
    ("thymio+dbus://session/", "node name"),
    ("thymio+dbus://session/a/b", "node name"),
    ("thymio+dbus://session/t?max_speed=0", "max_speed"),
    ("thymio+dbus://session/t?max_speed=501", "max_speed"),
    ("thymio+dbus://session/t?max_speed=fast", "max_speed"),
    ("thymio+dbus://session/t?watchdog_ms=50", "watchdog_ms"),
    ("thymio+dbus://session/t?timeout_s=0", "timeout_s"),
    ("thymio+dbus://session/t?speed=3", "unknown option(s) speed"),
])
def test_bad_urls_are_config_errors(url: str, needle: str) -> None:
    with pytest.raises(ConfigError) as info:
        open_driver(url)
    assert needle in str(info.value) and url in str(info.value)


def test_keyword_options_are_rejected() -> None:
    with pytest.raises(ConfigError, match="in the URL"):
        open_driver("thymio+dbus://session/thymio-II", realtime=True)


@pytest.mark.parametrize("value, max_speed, units", [
    (1.0, 500, 500), (-1.0, 500, -500), (0.5, 300, 150), (-0.25, 200, -50), (0.0, 500, 0),
    (0.001, 500, 0), (0.003, 500, 2),
])
def test_to_thymio_units(value: float, max_speed: int, units: int) -> None:
    assert to_thymio_units(value, max_speed) == units


@pytest.mark.parametrize("watchdog_ms, tick_ms, ticks", [(500, 50, 9), (100, 10, 9),
                                                         (1234, 123, 9), (30000, 3000, 9)])
def test_render_script_fills_the_template(watchdog_ms: int, tick_ms: int, ticks: int) -> None:
    text = render_script('bot "1" <a&b>', 7, watchdog_ms)
    assert "$" not in text
    assert f'<constant value="{tick_ms}" name="TICK_MS"/>' in text
    assert f'<constant value="{ticks}" name="WATCHDOG_TICKS"/>' in text
    assert '<node nodeId="7" name="bot &quot;1&quot; &lt;a&amp;b&gt;">' in text
    assert f"var {SENSORS_VARIABLE}[15]" in text
    assert f'<constant value="{BEAT_MS}" name="BEAT_MS"/>' in text
    assert "timer.period[1] = BEAT_MS" in text
    assert f"{SENSORS_VARIABLE}[{BEAT_INDEX}] = ({SENSORS_VARIABLE}[{BEAT_INDEX}] + 1)" in text


# -- missing bus, service, node -------------------------------------------------------------
def test_missing_bus_address(tmp_path: Path) -> None:
    address = f"unix:path={tmp_path / 'no-bus'}"
    with pytest.raises(DriverNotFound, match="cannot connect") as info:
        open_driver(f"thymio+dbus://session/{NODE}?address={address}&timeout_s=1")
    assert address in str(info.value)


def test_missing_session_bus_variable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DBUS_SESSION_BUS_ADDRESS", raising=False)
    with pytest.raises(DriverNotFound, match="DBUS_SESSION_BUS_ADDRESS is not set"):
        open_driver(f"thymio+dbus://session/{NODE}?timeout_s=1")


def test_missing_system_bus(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    address = f"unix:path={tmp_path / 'no-system-bus'}"
    monkeypatch.setenv("DBUS_SYSTEM_BUS_ADDRESS", address)
    with pytest.raises(DriverNotFound, match="cannot connect to the system bus") as info:
        open_driver(f"thymio+dbus://system/{NODE}?timeout_s=1")
    assert address in str(info.value)


def test_missing_service(tmp_path: Path) -> None:
    require_components("dbus-daemon", locale=False)
    stack = AsebaStack(tmp_path)
    try:
        stack.start_bus()
        with pytest.raises(DriverNotFound, match=SERVICE.replace(".", r"\.")) as info:
            open_driver(stack.url(timeout_s=1))
        assert "asebamedulla" in str(info.value)
    finally:
        stack.close()


def test_missing_node(shared_stack: AsebaStack) -> None:  # noqa: F811
    with pytest.raises(DriverNotFound, match="node 'nonode' not on medulla's network") as info:
        open_driver(shared_stack.url("nonode", timeout_s=5))  # a slow medulla still answers
    assert NODE in str(info.value)  # the nodes that are there


def test_a_node_still_missing_at_the_deadline_is_not_a_timeout(
    shared_stack: AsebaStack, monkeypatch: pytest.MonkeyPatch,  # noqa: F811
) -> None:
    # medulla answers the first GetNodesList without the node, then hangs: the poll that
    # the deadline cuts short must not turn "not listed" into "no reply" (a loaded machine)
    sleep = asyncio.sleep
    stopped: list[int] = []

    async def stop_medulla_then_sleep(delay: float) -> None:
        if not stopped:
            os.kill(shared_stack.medulla.pid, signal.SIGSTOP)
            stopped.append(shared_stack.medulla.pid)
        await sleep(delay)

    monkeypatch.setattr(thymio_dbus.asyncio, "sleep", stop_medulla_then_sleep)
    try:
        with pytest.raises(DriverNotFound, match="node 'nonode' not on medulla's network"):
            open_driver(shared_stack.url("nonode", timeout_s=2))
    finally:
        for pid in stopped:
            os.kill(pid, signal.SIGCONT)
    assert stopped, "the driver never polled a second time"


def test_a_program_that_does_not_compile_is_reported(
    shared_stack: AsebaStack, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,  # noqa: F811
) -> None:
    broken = tmp_path / "broken.aesl"
    broken.write_text(thymio_dbus.SCRIPT_TEMPLATE.read_text().replace(
        "robotctl.ticks = WATCHDOG_TICKS", "robotctl.ticks = = WATCHDOG_TICKS"))
    monkeypatch.setattr(thymio_dbus, "SCRIPT_TEMPLATE", broken)
    scripts = set(Path(tempfile.gettempdir()).glob("robotctl-*.aesl"))
    with pytest.raises(DriverProtocolError, match="the on-robot program did not load"):
        open_driver(shared_stack.url(timeout_s=1))
    assert set(Path(tempfile.gettempdir()).glob("robotctl-*.aesl")) <= scripts  # none left


# -- commands and sensing on the shared stack (the robot only spins, so it stays put) ---------
def test_wheel_commands_reach_motor_targets(shared_stack: AsebaStack) -> None:  # noqa: F811
    with open_driver(shared_stack.url(max_speed=300)) as drv:
        drv.set_wheels(1.0, -0.5)
        assert target(shared_stack) == (300, -150)
        drv.set_wheels(-1.0, 1.0)
        assert target(shared_stack) == (-300, 300)
        for bad in [(1.5, 0.0), (0.0, -1.01), (math.nan, 0.0), (0.0, math.inf)]:
            with pytest.raises(ValueError, match="wheel speed must be in"):
                drv.set_wheels(*bad)
        assert target(shared_stack) == (-300, 300)  # the rejected commands sent nothing
        drv.stop()
        assert target(shared_stack) == (0, 0)


def test_read_is_one_get_variable_with_every_sensor(
    shared_stack: AsebaStack,  # noqa: F811
) -> None:
    require_components("dbus-monitor", locale=False)
    peer = shared_stack.peer
    with open_driver(shared_stack.url()) as drv, CallMonitor(shared_stack) as monitor:
        drv.stop()  # nothing held, so the keep-alive sends nothing meanwhile
        drv.read()  # and a read answered within POLL_S keeps the node watcher quiet
        peer.call("PingNetwork")
        readings = [drv.read() for _ in range(3)]
        peer.call("PingNetwork")
        calls = monitor.wait_for(peer.name, "PingNetwork", 2)
        marks = [i for i, c in enumerate(calls) if c.sender == peer.name]
        between = calls[marks[0] + 1 : marks[1]]
        assert [(c.member, c.args) for c in between] == [
            ("GetVariable", (f'string "{NODE}"', f'string "{SENSORS_VARIABLE}"'))
        ] * 3
        assert len({c.sender for c in between}) == 1

        for s in readings:
            assert (len(s.proximity), len(s.ground), len(s.wheel_speeds),
                    len(s.acceleration)) == (7, 2, 2, 3)
        assert readings[0].time_s < readings[1].time_s < readings[2].time_s

        drv.set_wheels(0.4, -0.4)
        deadline = time.monotonic() + 5
        while not ((s := drv.read()).wheel_speeds[0] > 0.3 and s.wheel_speeds[1] < -0.3):
            assert time.monotonic() < deadline, "wheel speeds never followed the command"
        direct_ground = peer.get("prox.ground.delta")
        direct_speeds = peer.get("motor.left.speed") + peer.get("motor.right.speed")
        direct_acc = peer.get("acc")
        assert s.wheel_speeds == pytest.approx((0.4, -0.4), abs=0.05)
        assert [v * 500 for v in s.wheel_speeds] == pytest.approx(direct_speeds, abs=25)
        assert list(s.ground) == pytest.approx(direct_ground, abs=80)
        assert min(s.ground) > 500  # the white arena floor, not an unfilled slot
        assert list(s.acceleration) == pytest.approx(direct_acc, abs=3)
        assert s.proximity == (0.0,) * 7  # nothing within reach in the middle of the arena


def test_keep_alive_holds_a_command_past_the_watchdog(
    shared_stack: AsebaStack,  # noqa: F811
) -> None:
    # 600 ms: the robot stops 480-540 ms after the last re-send reached it, and re-sends come
    # every 200 ms, so a send may be late by 280 ms (emulated arm64 under load has been late
    # by more than the 140 ms a 300 ms watchdog leaves) before the robot stops
    with open_driver(shared_stack.url(watchdog_ms=600)) as drv:
        drv.set_wheels(0.2, -0.2)
        seen = set()
        end = time.monotonic() + 2.4  # four watchdog periods without a new command
        while time.monotonic() < end:
            seen.add(target(shared_stack))
        assert seen == {(100, -100)}
        drv.stop()
        assert target(shared_stack) == (0, 0)


CHILD = """
import sys, time
from drivers import open_driver
drv = open_driver(sys.argv[1])
while True:
    drv.set_wheels(0.4, -0.4)
    print("driving", flush=True)
    time.sleep(float(sys.argv[2]))
"""


def test_dead_man_timer_stops_a_killed_controller(shared_stack: AsebaStack) -> None:  # noqa: F811
    watchdog_s, period_s = 0.5, 0.2
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, shared_stack.url(watchdog_ms=500), str(period_s)],
        stdout=subprocess.PIPE, env={**shared_stack.env, "PYTHONPATH": str(REPO)},
    )
    try:
        with selectors.DefaultSelector() as sel:
            sel.register(child.stdout, selectors.EVENT_READ)
            assert sel.select(15), "the controller process never started driving"
        assert child.stdout.readline() == b"driving\n"
        time.sleep(2 * watchdog_s)  # it keeps driving while it lives
        assert target(shared_stack) == (200, -200)
        child.send_signal(signal.SIGKILL)
        killed = time.monotonic()
        while target(shared_stack) != (0, 0):
            assert time.monotonic() - killed < 5, "the robot never stopped"
        stopped_after = time.monotonic() - killed
        assert stopped_after <= watchdog_s + period_s
        deadline = time.monotonic() + 5
        while abs(shared_stack.peer.get("motor.left.speed")[0]) > 10:
            assert time.monotonic() < deadline, "the wheels kept turning"
    finally:
        child.kill()
        child.wait(5)
        child.stdout.close()


def test_close_stops_the_motors_and_releases_the_driver(
    shared_stack: AsebaStack,  # noqa: F811
) -> None:
    drv = open_driver(shared_stack.url())
    drv.set_wheels(-0.3, 0.3)
    assert target(shared_stack) == (-150, 150)
    drv.close()
    assert target(shared_stack) == (0, 0)
    assert drv.closed and "closed" in repr(drv)
    with pytest.raises(DriverError, match="closed"):
        drv.read()
    drv.close()  # twice is fine
    assert not [t for t in threading.enumerate() if t.name.startswith("thymio-dbus")]


# -- fresh stacks: motion in the arena, medulla restarts ---------------------------------------
def test_robot_moves_in_the_playground(tmp_path: Path) -> None:
    # 20 cm from the +x wall, facing it.
    with running_stack(tmp_path, x=85.0, y=55.0, angle=0.0) as stack, \
            open_driver(stack.url()) as drv:
        assert drv.read().proximity == (0.0,) * 7
        drv.set_wheels(0.5, 0.5)
        deadline = time.monotonic() + 10
        while (s := drv.read()).proximity[2] < 3000:  # the front sensor sees the wall
            assert time.monotonic() < deadline, f"never reached the wall: {s}"
        assert s.wheel_speeds == pytest.approx((0.5, 0.5), abs=0.05)
        assert s.proximity[5:] == (0.0, 0.0)  # the rear sensors see nothing
        drv.set_wheels(-0.5, -0.5)
        deadline = time.monotonic() + 10
        while max((s := drv.read()).proximity[:5]) > 0:
            assert time.monotonic() < deadline, f"never backed away from the wall: {s}"
        assert s.wheel_speeds == pytest.approx((-0.5, -0.5), abs=0.05)


def test_medulla_restart_is_survived(tmp_path: Path) -> None:
    with running_stack(tmp_path) as stack, \
            open_driver(stack.url(timeout_s=5, watchdog_ms=300)) as drv:
        drv.set_wheels(0.3, -0.3)
        stack.stop_medulla()
        for attempt in (lambda: drv.set_wheels(0.3, -0.3), drv.read):
            began = time.monotonic()
            with pytest.raises((DriverDisconnected, DriverTimeout)):
                attempt()
            assert time.monotonic() - began < drv.timeout_s  # failed fast: no wait for a timeout

        # The first command after medulla is back waits for the node, reloads and succeeds.
        stack.start_medulla(wait_node=False)
        drv.set_wheels(0.2, -0.2)
        assert target(stack) == (100, -100)
        deadline = time.monotonic() + 5
        while drv.read().wheel_speeds != pytest.approx((0.2, -0.2), abs=0.05):
            assert time.monotonic() < deadline, "read() never showed the new command"

        # A command held across a restart is not resumed: the robot stays stopped until told.
        stack.stop_medulla(signal.SIGKILL)
        stack.start_medulla()
        time.sleep(0.6)  # two watchdog periods
        assert target(stack) == (0, 0)
        drv.set_wheels(-0.2, 0.2)
        assert target(stack) == (-100, 100)

        # A restart while the driver sent nothing (no failed call told it): still survived.
        drv.stop()
        stack.stop_medulla()
        stack.start_medulla()
        drv.set_wheels(0.1, -0.1)
        assert target(stack) == (50, -50)


def test_a_hung_medulla_times_out(tmp_path: Path) -> None:
    with running_stack(tmp_path) as stack, open_driver(stack.url(timeout_s=0.5)) as drv:
        os.kill(stack.medulla.pid, signal.SIGSTOP)
        try:
            for attempt in (drv.read, lambda: drv.set_wheels(0.1, -0.1)):
                began = time.monotonic()
                with pytest.raises(DriverTimeout, match="no reply within 0.5 s"):
                    attempt()
                assert time.monotonic() - began < drv.timeout_s + 1.0
        finally:
            os.kill(stack.medulla.pid, signal.SIGCONT)
        drv.set_wheels(-0.1, 0.1)
        assert target(stack) == (-50, 50)


def test_a_hung_medulla_costs_each_call_one_timeout_and_is_not_a_dead_node(
    tmp_path: Path,
) -> None:
    # watchdog 300 ms: the keep-alive re-sends every 100 ms, so once medulla hangs its wheels
    # event is waiting for a reply (holding the lock) whenever a caller comes.
    with running_stack(tmp_path) as stack, \
            open_driver(stack.url(timeout_s=1.0, watchdog_ms=300)) as drv:
        drv.set_wheels(0.1, -0.1)
        os.kill(stack.medulla.pid, signal.SIGSTOP)
        try:
            time.sleep(0.3)
            times = []
            for attempt in (lambda: drv.set_wheels(0.2, -0.2), drv.read, drv.stop,
                            lambda: drv.set_wheels(0.2, -0.2)):
                began = time.monotonic()
                with pytest.raises(DriverTimeout, match="no reply within 1 s"):
                    attempt()
                times.append(time.monotonic() - began)
            assert max(times) < drv.timeout_s + 0.3, times  # never a keep-alive wait plus ours
            assert min(times) > 0.5 * drv.timeout_s, times  # it did wait for medulla
            # Medulla awake for a moment between hangs answers what waited (the watcher's
            # GetNodesList too), not the node's reply: that must not make the node dead.
            for _ in range(3):
                os.kill(stack.medulla.pid, signal.SIGCONT)
                stack.peer.call("GetNodesList")  # after what the driver sent before
                os.kill(stack.medulla.pid, signal.SIGSTOP)
                time.sleep(0.6)
        finally:
            os.kill(stack.medulla.pid, signal.SIGCONT)
        # Hung for over 5 s, far past the dead-node threshold: still not taken for dead.
        drv.set_wheels(-0.1, 0.1)
        assert target(stack) == (-50, 50)
        assert "dead" not in repr(drv)


def drive_until_it_fails(drv: thymio_dbus.ThymioDBusDriver, killed: float,
                         limit_s: float = 3.0) -> DriverDisconnected:
    """Re-send a command every 50 ms, as a controller does, until the driver raises."""
    while time.monotonic() - killed < limit_s:
        try:
            drv.set_wheels(0.3, -0.3)
        except DriverDisconnected as e:
            return e
        time.sleep(0.05)
    pytest.fail(f"the driver never noticed the dead node within {limit_s} s")


def test_a_dead_node_fails_the_next_calls_and_a_new_medulla_revives_it(tmp_path: Path) -> None:
    with running_stack(tmp_path) as stack, open_driver(stack.url(timeout_s=2)) as drv:
        drv.set_wheels(0.3, -0.3)
        assert target(stack) == (150, -150)
        time.sleep(0.5)  # the watcher has seen the heartbeat advance a few times
        killed = stack.kill_playground()
        error = drive_until_it_fails(drv, killed)
        assert time.monotonic() - killed < 1.5
        assert f"node '{NODE}' stopped answering" in str(error)
        assert str(error).count(drv.url) == 1
        assert "dead" in repr(drv)
        for attempt in (drv.stop, drv.read, lambda: drv.set_wheels(0.1, 0.1)):
            began = time.monotonic()
            with pytest.raises(DriverDisconnected, match="stopped answering"):
                attempt()
            assert time.monotonic() - began < 0.1  # at once, not after a timeout

        # Medulla does not reconnect to a restarted playground; a new medulla does, and the
        # next command reloads the program.
        stack.stop_medulla()
        stack.start_playground()
        stack.start_medulla()
        drv.set_wheels(0.2, -0.2)
        assert target(stack) == (100, -100)
        assert "loaded" in repr(drv)
        time.sleep(1.0)  # the watcher sees the new node's heartbeat
        drv.set_wheels(-0.2, 0.2)
        assert target(stack) == (-100, 100)


def test_a_read_waiting_for_a_dead_node_fails_when_it_is_seen_dead(tmp_path: Path) -> None:
    # Nothing held and a long timeout: only the watcher can end the read, well before 5 s.
    with running_stack(tmp_path) as stack, open_driver(stack.url(timeout_s=5)) as drv:
        drv.read()
        killed = stack.kill_playground()
        with pytest.raises(DriverDisconnected, match="stopped answering"):
            drv.read()  # medulla never answers GetVariable for a dead node
        assert time.monotonic() - killed < 1.5
        began = time.monotonic()
        drv.close()
        assert time.monotonic() - began < 0.5


def test_robotctl_drive_fails_in_one_line_when_the_node_dies(tmp_path: Path) -> None:
    with running_stack(tmp_path) as stack:
        url = stack.url()
        child = subprocess.Popen(
            [sys.executable, "-m", "robotctl.cli", "drive", "--driver", url,
             "--left", "0.3", "--right", "0.3", "--seconds", "10"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            env={**stack.env, "PYTHONPATH": str(REPO)},
        )
        try:
            stack.peer.wait_until("the robot driving",
                                  lambda: child.poll() is not None or target(stack) == (150, 150),
                                  15)
            assert child.poll() is None, child.communicate()
            killed = stack.kill_playground()
            out, err = child.communicate(timeout=8)
            failed_after = time.monotonic() - killed
        finally:
            child.kill()
            child.communicate()
        assert child.returncode == 1, (out, err)
        assert failed_after < 2.0  # not the remaining drive time
        errors = [line for line in err.splitlines() if "error:" in line]
        assert len(errors) == 1 and errors[0] == err.splitlines()[-1], err
        assert errors[0].startswith("robotctl drive: error: ")
        assert "stopped answering" in errors[0] and errors[0].count(url) == 1
        assert "Traceback" not in err and "stopped" not in out


def test_every_error_names_the_url_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture,
) -> None:
    errors: list[tuple[str, DriverError]] = []

    def expect(kind: type[DriverError], url: str, attempt: object) -> None:
        with pytest.raises(kind) as info:
            attempt()  # type: ignore[operator]
        errors.append((url, info.value))

    caplog.set_level(logging.DEBUG, logger="drivers.thymio_dbus")
    no_bus = f"thymio+dbus://session/{NODE}?address=unix:path={tmp_path / 'no-bus'}&timeout_s=1"
    expect(DriverNotFound, no_bus, lambda: open_driver(no_bus))
    with running_stack(tmp_path / "stack") as stack:
        # replies in time even from a slow (emulated, loaded) medulla; only the hang times out
        nonode = stack.url("nonode", timeout_s=5)
        expect(DriverNotFound, nonode, lambda: open_driver(nonode))
        url = stack.url(timeout_s=2)

        broken = tmp_path / "broken.aesl"
        broken.write_text(thymio_dbus.SCRIPT_TEMPLATE.read_text().replace(
            "robotctl.ticks = WATCHDOG_TICKS", "robotctl.ticks = = WATCHDOG_TICKS"))
        with monkeypatch.context() as m:
            m.setattr(thymio_dbus, "SCRIPT_TEMPLATE", broken)
            expect(DriverProtocolError, url, lambda: open_driver(url))

        drv = open_driver(url)
        drv.set_wheels(0.1, -0.1)
        os.kill(stack.medulla.pid, signal.SIGSTOP)
        try:
            expect(DriverTimeout, url, drv.read)
            expect(DriverTimeout, url, lambda: drv.set_wheels(0.1, -0.1))
        finally:
            os.kill(stack.medulla.pid, signal.SIGCONT)
        drv.set_wheels(0.1, -0.1)
        errors.append((url, drive_until_it_fails(drv, stack.kill_playground())))
        expect(DriverDisconnected, url, drv.read)

        stack.stop_medulla()
        expect(DriverDisconnected, url, lambda: drv.set_wheels(0.1, 0.1))
        expect(DriverNotFound, url, lambda: open_driver(url))
        drv.close()
        expect(DriverError, url, drv.read)

    kinds = {type(e) for _, e in errors}
    assert kinds == {DriverNotFound, DriverProtocolError, DriverTimeout, DriverDisconnected,
                     DriverError}
    for used, e in errors:
        assert str(e).count(used) == 1, str(e)
        assert "\n" not in str(e)
    logged = [r.getMessage() for r in caplog.records if r.name == "drivers.thymio_dbus"]
    assert any("keep-alive failed" in m for m in logged)  # the hang made it log
    for message in logged:
        assert message.count(url) <= 1, message


def test_a_program_loaded_by_someone_else_is_reloaded_not_taken_for_a_dead_node(
    shared_stack: AsebaStack, tmp_path: Path,  # noqa: F811
) -> None:
    other = tmp_path / "other.aesl"
    other.write_text('<!DOCTYPE aesl-source>\n<network>\n<keywords flag="true"/>\n'
                     f'<node nodeId="1" name="{NODE}">\nvar other = 1\n</node>\n</network>\n')
    with open_driver(shared_stack.url()) as drv:
        drv.stop()
        shared_stack.peer.call("LoadScripts", "s", (str(other),))  # Aseba Studio would do this
        time.sleep(1.5)  # the watcher's heartbeat reads are refused meanwhile
        assert "dead" not in repr(drv)
        drv.set_wheels(0.2, -0.2)
        assert target(shared_stack) == (100, -100)
        assert len(shared_stack.peer.get(SENSORS_VARIABLE)) == thymio_dbus.SENSORS_LENGTH
