"""The Khepera II serial driver against the emulator on a real pty, faults included.

Every driver call that could block runs under ``bounded()``: a hang fails the test instead of
stalling the suite; the bound is generous (seconds), it checks "no hang", not speed.
"""

from __future__ import annotations

import logging
import math
import random
import re
import threading
import time
from collections.abc import Callable, Iterator
from typing import TypeVar

import pytest

from drivers import open_driver
from drivers.khepera_serial import (
    METRES_PER_PULSE,
    WHEEL_BASE_M,
    KheperaSerialDriver,
    parse_reply,
    scale_speed,
)
from robotctl.errors import (
    ConfigError,
    DriverDisconnected,
    DriverError,
    DriverNotFound,
    DriverProtocolError,
    DriverTimeout,
)
from tests.khepera_emulator import FAULTS, Fault, KheperaEmulator

T = TypeVar("T")
PROXIMITY = (10, 20, 30, 40, 1023, 60, 0, 80)
AMBIENT = (400, 410, 420, 430, 440, 450, 460, 470)


@pytest.fixture
def emu() -> Iterator[KheperaEmulator]:
    with KheperaEmulator(proximity=PROXIMITY, ambient=AMBIENT) as e:
        yield e


def bounded(fn: Callable[[], T], limit_s: float = 5.0) -> T:
    """Run ``fn`` in a thread; fail the test if it has not returned or raised after ``limit_s``."""
    outcome: dict[str, object] = {}

    def call() -> None:
        try:
            outcome["value"] = fn()
        except BaseException as e:  # handed back to the test thread below
            outcome["error"] = e

    thread = threading.Thread(target=call, daemon=True)
    thread.start()
    thread.join(limit_s)
    if thread.is_alive():
        pytest.fail(f"driver call still blocked after {limit_s} s")
    if "error" in outcome:
        raise outcome["error"]  # type: ignore[misc]
    return outcome["value"]  # type: ignore[return-value]


def open_bounded(url: str) -> KheperaSerialDriver:
    return bounded(lambda: open_driver(url))  # type: ignore[return-value]


# -- pure logic -------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("value", "max_speed", "units"),
    [(0.0, 10, 0), (1.0, 10, 10), (-1.0, 10, -10), (0.55, 10, 6), (-0.55, 10, -6), (0.04, 10, 0),
     (0.05, 10, 1), (-0.05, 10, -1), (0.5, 127, 64), (-0.25, 20, -5), (-0.0, 10, 0)],
)
def test_scale_speed_rounds_half_away_from_zero(value: float, max_speed: int, units: int) -> None:
    assert scale_speed(value, max_speed) == units


@pytest.mark.parametrize(
    ("line", "letter", "values"),
    [
        (b"d", "d", ()),
        (b"e,-5,7", "e", (-5, 7)),
        (b"h,-2147483648,2147483647", "h", (-(2**31), 2**31 - 1)),
        (b"n,0,1,2,3,4,5,6,1023", "n", (0, 1, 2, 3, 4, 5, 6, 1023)),
        (b"e,5", "e", None),                    # too few values
        (b"d,0", "d", None),                    # too many
        (b"x,5,7", "e", None),                  # wrong letter
        (b"E,5,7", "e", None),                  # an echo of the command is not a reply
        (b"n,0,1,2,3,4,5,6,1024", "n", None),   # past 10 bits
        (b"o,0,1,2,3,4,5,-1,7", "o", None),     # negative light
        (b"e,1_0,2", "e", None),                # int() would take it; the protocol does not
        (b"e, 5,7", "e", None),
        (b"e,5,", "e", None),
        (b"e,\xff,7", "e", None),
        (b"\x8f#!\x00q,,7", "n", None),
    ],
)
def test_parse_reply(line: bytes, letter: str, values: tuple[int, ...] | None) -> None:
    assert parse_reply(line, letter) == values


# -- opening ------------------------------------------------------------------------------------
@pytest.mark.parametrize("baud", [9600, 19200, 38400, 115200])
def test_open_sets_the_baud_rate_and_checks_the_robot_answers(
    emu: KheperaEmulator, baud: int
) -> None:
    with open_bounded(emu.url(baud=baud)) as driver:
        assert emu.baud() == baud
        assert driver.baud == baud and driver.port == emu.path
        assert emu.lines() == ["H"]


def test_default_baud_is_38400(emu: KheperaEmulator) -> None:
    with open_bounded(emu.url()):
        assert emu.baud() == 38400


@pytest.mark.parametrize(
    ("query", "complaint"),
    [("baud=57600", "baud must be one of"), ("baud=fast", "baud must be an integer"),
     ("max_speed=0", "max_speed must be in"), ("max_speed=128", "max_speed must be in"),
     ("timeout_s=0", "timeout_s must be in"), ("retries=-1", "retries must be in"),
     ("parity=E", "unknown option(s) parity")],
)
def test_bad_options_are_config_errors_and_touch_nothing(
    emu: KheperaEmulator, query: str, complaint: str
) -> None:
    with pytest.raises(ConfigError, match=re.escape(complaint)):
        open_driver(f"{emu.url()}?{query}")
    time.sleep(0.05)  # a command the driver might wrongly have sent would arrive by now
    assert emu.lines() == []


@pytest.mark.parametrize("url", ["khepera+serial://dev/ttyUSB0", "khepera+serial://",
                                 "khepera+serial:///"])
def test_a_url_without_a_device_path_is_a_config_error(url: str) -> None:
    with pytest.raises(ConfigError, match="three slashes"):
        open_driver(url)


def test_options_in_code_work_like_url_options_and_may_not_repeat_them(
    emu: KheperaEmulator,
) -> None:
    with open_bounded(emu.url(baud=9600)) as d:
        assert d.max_speed == 10
    driver = bounded(lambda: open_driver(emu.url(baud=9600), max_speed=20, timeout_s=0.25))
    with driver:
        assert (driver.max_speed, driver.timeout_s, emu.baud()) == (20, 0.25, 9600)
    with pytest.raises(ConfigError, match="'baud' given twice"):
        open_driver(emu.url(baud=9600), baud=19200)


def test_a_missing_device_is_driver_not_found_naming_the_port(tmp_path) -> None:
    port = tmp_path / "ttyUSB7"
    with pytest.raises(DriverNotFound, match=str(port)):
        open_driver(f"khepera+serial://{port}")


def test_a_file_that_is_not_a_serial_port_is_a_driver_error(tmp_path) -> None:
    port = tmp_path / "notatty"
    port.write_bytes(b"")
    with pytest.raises(DriverError, match=f"{port}: cannot open the serial port"):
        open_driver(f"khepera+serial://{port}")


def test_a_port_in_use_is_refused_and_free_again_after_close(emu: KheperaEmulator) -> None:
    first = open_bounded(emu.url())
    with pytest.raises(DriverError, match="in use by another program"):
        open_driver(emu.url())
    first.close()
    with open_bounded(emu.url()):
        pass


@pytest.mark.parametrize(("kind", "times"), [("garbage", 4), ("silent", 1)])
def test_a_robot_that_does_not_answer_at_open_fails_and_releases_the_port(
    emu: KheperaEmulator, kind: str, times: int
) -> None:
    emu.inject(Fault(kind, letter="H", times=times))  # every attempt the open makes
    error = DriverProtocolError if kind == "garbage" else DriverTimeout
    with pytest.raises(error, match=emu.path) as info:
        open_bounded(emu.url(timeout_s=0.2))
    if kind == "garbage":
        assert "baud" in str(info.value)
    with open_bounded(emu.url()):  # not left locked by the failed open
        pass


# -- commands and readings ----------------------------------------------------------------------
def test_wheel_commands_are_scaled_to_motor_units(emu: KheperaEmulator) -> None:
    with open_bounded(emu.url(max_speed=20)) as driver:
        bounded(lambda: driver.set_wheels(0.55, -1.0))
        bounded(lambda: driver.set_wheels(1.0, 0.025))
        assert emu.speeds == (20, 1)
    assert emu.lines("D") == ["D,11,-20", "D,20,1", "D,0,0"]


@pytest.mark.parametrize("bad", [(1.5, 0.0), (0.0, -1.01), (math.nan, 0.0), (0.0, math.inf)])
def test_out_of_range_wheel_commands_raise_and_never_reach_the_robot(
    emu: KheperaEmulator, bad: tuple[float, float]
) -> None:
    with open_bounded(emu.url()) as driver:
        with pytest.raises(ValueError, match="wheel speed must be in"):
            driver.set_wheels(*bad)
        assert emu.lines("D") == []
    assert emu.lines("D") == ["D,0,0"]


def test_read_sends_n_o_e_h_and_returns_every_sensor(emu: KheperaEmulator) -> None:
    with open_bounded(emu.url(max_speed=20)) as driver:
        bounded(lambda: driver.set_wheels(0.25, -0.5))
        before = time.monotonic()
        s = bounded(driver.read)
        assert emu.lines()[-4:] == ["N", "O", "E", "H"]
        assert s.proximity == tuple(float(v) for v in PROXIMITY)
        assert s.ambient == tuple(float(v) for v in AMBIENT)
        assert s.wheel_speeds == (0.25, -0.5)
        assert s.odometry is not None and s.ground == () and s.acceleration == ()
        assert before <= s.time_s <= time.monotonic()
        emu.proximity = (0, 0, 0, 0, 0, 0, 900, 901)
        assert bounded(driver.read).proximity[6:] == (900.0, 901.0)


def test_odometry_integrates_encoder_steps(emu: KheperaEmulator) -> None:
    with open_bounded(emu.url()) as driver:
        def drive(left: float, right: float, seconds: float) -> tuple[float, float, float]:
            bounded(lambda: driver.set_wheels(left, right))
            time.sleep(seconds)
            bounded(driver.stop)  # stopped, the encoders hold still while read() runs
            return bounded(driver.read).odometry

        x, y, heading = drive(0.5, 0.5, 0.2)
        pulses = int(emu.positions()[0])
        assert pulses > 0
        assert (x, y, heading) == pytest.approx((pulses * METRES_PER_PULSE, 0.0, 0.0), abs=1e-12)

        left0, right0 = emu.positions()
        _, _, heading = drive(-0.5, 0.5, 0.2)  # turn on the spot, counter-clockwise
        left1, right1 = emu.positions()
        turn = ((int(right1) - int(right0)) - (int(left1) - int(left0))) * METRES_PER_PULSE
        assert heading == pytest.approx(math.remainder(turn / WHEEL_BASE_M, math.tau), abs=1e-12)
        assert abs(heading) > 0.2

        bounded(driver.reset_odometry)
        assert emu.lines()[-1] == "G,0,0" and emu.positions() == (0.0, 0.0)
        assert bounded(driver.read).odometry == (0.0, 0.0, 0.0)

        # an arc: compare with the circle it describes (radius from the wheel distances)
        x, y, heading = drive(0.3, 0.7, 0.25)
        dl, dr = (int(p) * METRES_PER_PULSE for p in emu.positions())
        theta = (dr - dl) / WHEEL_BASE_M
        radius = WHEEL_BASE_M / 2 * (dl + dr) / (dr - dl)
        expected = (radius * math.sin(theta), radius * (1 - math.cos(theta)),
                    math.remainder(theta, math.tau))
        assert (x, y, heading) == pytest.approx(expected, abs=1e-9)


# -- faults -------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["garbage", "wrong-letter", "short", "out-of-range"])
def test_one_bad_reply_is_resynchronised(emu: KheperaEmulator, kind: str) -> None:
    with open_bounded(emu.url()) as driver:
        emu.inject(Fault(kind, letter="N"))
        assert bounded(driver.read).proximity == tuple(float(v) for v in PROXIMITY)
        assert emu.lines()[-5:] == ["N", "N", "O", "E", "H"]  # resent once


def test_bad_replies_past_the_retries_raise_a_protocol_error(emu: KheperaEmulator) -> None:
    with open_bounded(emu.url(retries=2)) as driver:
        emu.inject(Fault("garbage", letter="E", times=3, payload=b"e,1;2\r\n"))
        with pytest.raises(DriverProtocolError) as info:
            bounded(driver.read)
        message = str(info.value)
        assert emu.path in message and "'E'" in message and "b'e,1;2'" in message
        assert "3 attempts" in message
        assert emu.lines("E") == ["E"] * 3
        assert bounded(driver.read).wheel_speeds == (0.0, 0.0)  # the link recovered


def test_an_echoed_command_is_not_taken_for_the_reply(emu: KheperaEmulator) -> None:
    with open_bounded(emu.url(retries=0)) as driver:
        emu.inject(Fault("garbage", letter="D", payload=b"D,5,5\r\n"))
        with pytest.raises(DriverProtocolError, match="'D,5,5'"):
            bounded(lambda: driver.set_wheels(0.5, 0.5))


def test_a_missing_reply_times_out_and_the_link_recovers(emu: KheperaEmulator) -> None:
    with open_bounded(emu.url(timeout_s=0.2)) as driver:
        emu.inject(Fault("silent", letter="D"))
        with pytest.raises(DriverTimeout, match=f"{emu.path}: no valid reply to 'D,3,3'"):
            bounded(lambda: driver.set_wheels(0.3, 0.3))
        assert emu.lines("D") == ["D,3,3"]  # a timeout is not resent: it would double the wait
        bounded(lambda: driver.set_wheels(0.4, 0.4))
        assert emu.speeds == (4, 4)


def test_a_reply_slower_than_the_timeout_raises_and_its_late_arrival_does_no_harm(
    emu: KheperaEmulator,
) -> None:
    with open_bounded(emu.url(timeout_s=0.2)) as driver:
        emu.inject(Fault("slow", letter="N", delay_s=0.6))
        with pytest.raises(DriverTimeout, match="'N'"):
            bounded(driver.read)
        emu.wait_for(lambda: emu.sent[-1].startswith(b"n,"), timeout_s=5)  # the late reply
        emu.proximity = (1,) * 8
        for _ in range(2):
            s = bounded(driver.read)
            assert s.proximity == (1.0,) * 8 and s.wheel_speeds == (0.0, 0.0)


def test_a_reply_within_the_timeout_is_taken(emu: KheperaEmulator) -> None:
    with open_bounded(emu.url(timeout_s=2.0)) as driver:
        emu.inject(Fault("slow", letter="O", delay_s=0.3))
        assert bounded(driver.read).ambient == tuple(float(v) for v in AMBIENT)


def test_half_a_reply_times_out_and_says_what_arrived(emu: KheperaEmulator) -> None:
    with open_bounded(emu.url(timeout_s=0.2)) as driver:
        emu.inject(Fault("partial", letter="E"))
        with pytest.raises(DriverTimeout, match="got b'e,' without a line end"):
            bounded(driver.read)


def test_a_hang_up_mid_command_is_driver_disconnected_and_close_still_works(
    emu: KheperaEmulator, caplog: pytest.LogCaptureFixture
) -> None:
    driver = open_bounded(emu.url())
    bounded(lambda: driver.set_wheels(0.5, 0.5))
    emu.inject(Fault("hangup", letter="N"))
    with pytest.raises(DriverDisconnected, match=f"{emu.path}: link lost during 'N'"):
        bounded(driver.read)
    assert emu.hung_up.is_set()
    with pytest.raises(DriverDisconnected, match=emu.path):
        bounded(lambda: driver.set_wheels(0.1, 0.1))
    with caplog.at_level(logging.WARNING, logger="drivers.base"):
        bounded(driver.close)
    assert driver.closed and "could not stop the motors" in caplog.text


def test_a_hang_up_while_idle_is_seen_by_the_next_command(emu: KheperaEmulator) -> None:
    with open_bounded(emu.url()) as driver:
        emu.hang_up()
        with pytest.raises(DriverDisconnected, match="link lost during 'D,1,1'"):
            bounded(lambda: driver.set_wheels(0.1, 0.1))


def test_close_stops_first_once_and_then_refuses_use(emu: KheperaEmulator) -> None:
    driver = open_bounded(emu.url())
    bounded(lambda: driver.set_wheels(-0.7, 0.7))
    bounded(driver.close)
    bounded(driver.close)
    assert emu.lines()[-2:] == ["D,-7,7", "D,0,0"] and emu.speeds == (0, 0)
    with pytest.raises(DriverError, match="driver is closed"):
        driver.read()
    with pytest.raises(DriverError, match="driver is closed"):
        driver.reset_odometry()
    assert repr(driver).endswith(" closed>")


def test_close_resynchronises_a_garbled_stop(emu: KheperaEmulator) -> None:
    driver = open_bounded(emu.url())
    bounded(lambda: driver.set_wheels(1.0, 1.0))
    emu.inject(Fault("garbage", letter="D"))
    bounded(driver.close)
    assert emu.lines("D") == ["D,10,10", "D,0,0", "D,0,0"] and emu.speeds == (0, 0)


def test_random_faults_never_raise_anything_but_driver_errors(emu: KheperaEmulator) -> None:
    rng = random.Random(3)
    kinds = [k for k in FAULTS if k != "hangup"]
    outcomes: dict[str, int] = {}
    with open_bounded(emu.url(timeout_s=0.1, retries=2)) as driver:
        for _ in range(40):
            if rng.random() < 0.5:
                emu.inject(Fault(rng.choice(kinds), letter=rng.choice("DNOEH"),
                                 times=rng.randint(1, 3), delay_s=0.15,
                                 payload=rng.randbytes(rng.randint(1, 12))))
            action = rng.choice([driver.read, lambda: driver.set_wheels(rng.uniform(-1, 1), 0.2)])
            try:
                bounded(action)
                outcomes["ok"] = outcomes.get("ok", 0) + 1
            except DriverError as e:
                outcomes[type(e).__name__] = outcomes.get(type(e).__name__, 0) + 1
        emu.hang_up()
        with pytest.raises(DriverDisconnected):
            bounded(driver.read)
    assert outcomes.get("ok", 0) > 0 and len(outcomes) > 1, outcomes
