"""drivers.base: URL parsing, open_driver, wheel-range checks and the Driver close protocol."""

from __future__ import annotations

import logging
import math

import pytest

from drivers.base import Driver, DriverURL, Sensors, check_wheel, open_driver
from robotctl.errors import ConfigError, DriverDisconnected, DriverError


class Recorder(Driver):
    """A tiny backend that records what the public methods hand it."""

    def __init__(self, stop_error: BaseException | None = None) -> None:
        super().__init__("test://recorder")
        self.calls: list[tuple] = []
        self.stop_error = stop_error

    def _set_wheels(self, left: float, right: float) -> None:
        if (left, right) == (0.0, 0.0) and self.stop_error is not None:
            self.calls.append(("stop failed",))
            raise self.stop_error
        self.calls.append(("wheels", left, right))

    def _read(self) -> Sensors:
        self.calls.append(("read",))
        return Sensors(time_s=1.5, proximity=(1.0, 2.0))

    def _close(self) -> None:
        self.calls.append(("close",))


# -- DriverURL ------------------------------------------------------------------------------------
def test_parse_splits_scheme_host_path_and_options() -> None:
    url = DriverURL.parse("khepera+serial:///dev/ttyUSB0?baud=38400&max_speed=10")
    assert (url.scheme, url.host, url.path) == ("khepera+serial", "", "/dev/ttyUSB0")
    assert url.params == {"baud": "38400", "max_speed": "10"}
    thymio = DriverURL.parse("thymio+dbus://session/thymio-II?address=unix:path=/tmp/b")
    assert (thymio.host, thymio.path) == ("session", "/thymio-II")
    assert thymio.params == {"address": "unix:path=/tmp/b"}


@pytest.mark.parametrize("text", ["", "sim", "/dev/ttyUSB0", "sim:centre", "://x"])
def test_parse_rejects_text_without_a_scheme(text: str) -> None:
    with pytest.raises(ConfigError, match="expected scheme://"):
        DriverURL.parse(text)


def test_parse_rejects_an_option_given_twice() -> None:
    with pytest.raises(ConfigError, match="option 'baud' given twice"):
        DriverURL.parse("khepera+serial:///dev/x?baud=9600&baud=38400")


def test_take_int_defaults_converts_and_checks() -> None:
    url = DriverURL.parse("x://h/p?a=5&b=7&c=x&d=200&e=")
    assert url.take_int("a", 1, lo=0, hi=10) == 5
    assert url.take_int("missing", 3) == 3
    assert url.take_int("b", 0, allowed=(5, 7)) == 7
    with pytest.raises(ConfigError, match="c must be an integer, got 'x'"):
        url.take_int("c", 0)
    with pytest.raises(ConfigError, match=r"d must be in \[0, 100\], got 200"):
        url.take_int("d", 0, lo=0, hi=100)
    with pytest.raises(ConfigError, match="e must be an integer, got ''"):
        url.take_int("e", 0)


def test_take_int_allowed_values() -> None:
    with pytest.raises(ConfigError, match=r"baud must be one of \(9600, 38400\), got 57600"):
        DriverURL.parse("x:///p?baud=57600").take_int("baud", 9600, allowed=(9600, 38400))


def test_take_float_defaults_converts_and_checks() -> None:
    url = DriverURL.parse("x:///p?t=0.25&u=nan&v=fast&w=3")
    assert url.take_float("t", 1.0, lo=0.0, hi=1.0) == 0.25
    assert url.take_float("missing", 0.5, lo=0.0, hi=1.0) == 0.5
    with pytest.raises(ConfigError, match="u must be in"):
        url.take_float("u", 0.5, lo=0.0, hi=1.0)
    with pytest.raises(ConfigError, match="v must be a number"):
        url.take_float("v", 0.5, lo=0.0, hi=1.0)
    with pytest.raises(ConfigError, match=r"w must be in \[0.0, 1.0\], got 3.0"):
        url.take_float("w", 0.5, lo=0.0, hi=1.0)


def test_finish_rejects_options_nobody_took() -> None:
    url = DriverURL.parse("x:///p?baud=9600&bad=1&worse=2")
    url.take_int("baud", 38400)
    with pytest.raises(ConfigError, match=r"unknown option\(s\) bad, worse"):
        url.finish()
    taken = DriverURL.parse("x:///p?baud=9600")
    taken.take("baud")
    taken.finish()


# -- open_driver ----------------------------------------------------------------------------------
def test_open_driver_rejects_an_unknown_scheme_and_lists_the_known_ones() -> None:
    with pytest.raises(ConfigError, match="unknown scheme 'serial'.*khepera\\+serial.*sim"):
        open_driver("serial:///dev/ttyUSB0")


def test_open_driver_routes_the_scheme_to_its_backend(tmp_path) -> None:
    # the Khepera backend parses the URL: its own option check and its own device error
    with pytest.raises(ConfigError, match="unknown option"):
        open_driver(f"khepera+serial://{tmp_path}/tty?speed=9")
    with pytest.raises(DriverError, match=f"{tmp_path}/tty: no such serial device"):
        open_driver(f"khepera+serial://{tmp_path}/tty")


# -- check_wheel ----------------------------------------------------------------------------------
@pytest.mark.parametrize("value", [-1, -1.0, -0.5, 0, 0.0, 0.999, 1, 1.0])
def test_check_wheel_accepts_the_normalised_range(value: float) -> None:
    result = check_wheel("left", value)
    assert result == value and type(result) is float


@pytest.mark.parametrize("value", [-1.0000001, 1.0000001, 1.5, -2, math.nan, math.inf, -math.inf])
def test_check_wheel_rejects_values_outside_it(value: float) -> None:
    with pytest.raises(ValueError, match=r"right wheel speed must be in \[-1, 1\]"):
        check_wheel("right", value)


def test_check_wheel_rejects_non_numbers() -> None:
    with pytest.raises(ValueError):
        check_wheel("left", "fast")  # type: ignore[arg-type]


# -- the Driver protocol --------------------------------------------------------------------------
def test_public_methods_reach_the_backend_with_checked_values() -> None:
    d = Recorder()
    d.set_wheels(1, -0.5)
    assert d.read() == Sensors(time_s=1.5, proximity=(1.0, 2.0))
    d.stop()
    assert d.calls == [("wheels", 1.0, -0.5), ("read",), ("wheels", 0.0, 0.0)]
    assert not d.closed and repr(d) == "<Recorder test://recorder>"


def test_out_of_range_commands_never_reach_the_backend() -> None:
    d = Recorder()
    for left, right in [(1.1, 0.0), (0.0, -3.0), (math.nan, 0.0)]:
        with pytest.raises(ValueError):
            d.set_wheels(left, right)
    assert d.calls == []


def test_close_stops_first_then_releases_once() -> None:
    d = Recorder()
    d.set_wheels(0.3, 0.3)
    d.close()
    d.close()
    assert d.calls == [("wheels", 0.3, 0.3), ("wheels", 0.0, 0.0), ("close",)]
    assert d.closed and repr(d) == "<Recorder test://recorder closed>"


@pytest.mark.parametrize("use", [lambda d: d.set_wheels(0.1, 0.1), lambda d: d.stop(),
                                 lambda d: d.read()])
def test_use_after_close_is_a_driver_error(use) -> None:
    d = Recorder()
    d.close()
    with pytest.raises(DriverError, match="test://recorder: driver is closed"):
        use(d)
    assert d.calls == [("wheels", 0.0, 0.0), ("close",)]


def test_context_manager_closes_on_an_exception() -> None:
    with pytest.raises(RuntimeError, match="boom"), Recorder() as d:
        d.set_wheels(0.5, 0.5)
        raise RuntimeError("boom")
    assert d.closed and d.calls[-2:] == [("wheels", 0.0, 0.0), ("close",)]


def test_a_failed_stop_is_logged_and_the_link_still_released(
    caplog: pytest.LogCaptureFixture,
) -> None:
    d = Recorder(stop_error=DriverDisconnected("test://recorder: cable out"))
    with caplog.at_level(logging.WARNING, logger="drivers.base"):
        d.close()
    assert d.closed and d.calls == [("stop failed",), ("close",)]
    assert "could not stop the motors while closing" in caplog.text and "cable out" in caplog.text


def test_an_unexpected_stop_error_propagates_but_the_link_is_released() -> None:
    d = Recorder(stop_error=KeyboardInterrupt())
    with pytest.raises(KeyboardInterrupt):
        d.close()
    assert d.closed and d.calls == [("stop failed",), ("close",)]
