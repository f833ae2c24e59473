"""``robotctl drive`` and ``robotctl sensors`` against the Khepera emulator on a real pty.

In-process through ``robotctl.cli.main``, and as real subprocesses sent SIGINT / SIGTERM or whose
reader goes away: the robot must be stopped (``D,0,0`` the last command) on every way out.
"""

from __future__ import annotations

import json
import math
import os
import queue
import select
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from robotctl.cli import main
from tests.khepera_emulator import Fault, KheperaEmulator

REPO = Path(__file__).resolve().parents[1]
PROXIMITY = (10, 20, 30, 40, 1023, 60, 0, 80)
SENSOR_KEYS = {"time_s", "proximity", "ground", "wheel_speeds", "acceleration", "ambient",
               "odometry", "range_scan"}


@pytest.fixture
def emu() -> Iterator[KheperaEmulator]:
    with KheperaEmulator(proximity=PROXIMITY) as e:
        yield e


def error_lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.strip()]


# -- drive, in process ----------------------------------------------------------------------------
def test_drive_holds_the_command_for_the_time_asked_then_stops(
    emu: KheperaEmulator, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["drive", "--driver", emu.url(), "--left", "0.5", "--right", "-0.3",
                 "--seconds", "0.5"])
    assert code == 0
    records = [r for r in emu.records if r.letter == "D"]
    held = [r for r in records if r.line == "D,5,-3"]
    # the hold, then drive's own stop (its failure would be an error) and close()'s
    assert [r.line for r in records] == ["D,5,-3"] * len(held) + ["D,0,0"] * 2
    assert records[-2].time_s - held[0].time_s >= 0.5  # held at least as long as asked
    assert emu.speeds == (0, 0)
    assert "stopped" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("args", "complaint"),
    [(["--left", "1.5", "--right", "0"], "--left wheel speed must be in [-1, 1]"),
     (["--left", "0", "--right", "-1.01"], "--right wheel speed must be in [-1, 1]"),
     (["--left", "nan", "--right", "0"], "--left wheel speed"),
     (["--left", "0.2", "--right", "0.2", "--seconds", "-1"],
      "--seconds: expected a duration in (0, 3600] s, got -1.0"),
     (["--left", "0.2", "--right", "0.2", "--seconds", "inf"], "--seconds: expected a duration"),
     (["--left", "0.2", "--right", "0.2", "--seconds", "1e300"],
      "--seconds: expected a duration in (0, 3600] s, got 1e+300"),
     (["--left", "0.2", "--right", "0.2", "--seconds", "3601"], "got 3601.0")],
)
def test_drive_rejects_bad_values_in_one_line_and_never_moves_the_robot(
    emu: KheperaEmulator, capsys: pytest.CaptureFixture[str], args: list[str], complaint: str
) -> None:
    if "--seconds" not in args:
        args = [*args, "--seconds", "1"]
    assert main(["drive", "--driver", emu.url(), *args]) == 1
    lines = error_lines(capsys.readouterr().err)
    assert len(lines) == 1 and lines[0].startswith("robotctl drive: error: ")
    assert complaint in lines[0]
    assert emu.lines() == []  # the port was never even opened


def test_drive_reports_a_missing_device_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    url = f"khepera+serial://{tmp_path}/ttyUSB0"
    assert main(["drive", "--driver", url, "--left", "0.1", "--right", "0.1",
                 "--seconds", "1"]) == 1
    lines = error_lines(capsys.readouterr().err)
    assert lines == [f"robotctl drive: error: {tmp_path}/ttyUSB0: no such serial device"]


def test_drive_survives_a_garbled_reply_and_still_stops(emu: KheperaEmulator) -> None:
    emu.inject(Fault("garbage", letter="D"))
    assert main(["drive", "--driver", emu.url(), "--left", "0.2", "--right", "0.2",
                 "--seconds", "0.1"]) == 0
    assert emu.lines("D")[:2] == ["D,2,2", "D,2,2"] and emu.lines()[-1] == "D,0,0"


def test_drive_turns_a_lost_link_into_a_one_line_error(
    emu: KheperaEmulator, capsys: pytest.CaptureFixture[str]
) -> None:
    emu.inject(Fault("hangup", letter="D"))
    assert main(["drive", "--driver", emu.url(), "--left", "0.2", "--right", "0.2",
                 "--seconds", "5"]) == 1
    err = capsys.readouterr().err
    assert "robotctl drive: error: " in err and "link lost during 'D,2,2'" in err
    assert "Traceback" not in err


def test_drive_on_the_simulator_ends_after_the_simulated_time(tmp_path: Path) -> None:
    # in a child process: a clock that stops advancing would spin forever, and must fail instead
    script = tmp_path / "drive_sim.py"
    script.write_text(
        "import json\n"
        "import robotctl.commands.drive as drive\n"
        "from robotctl.cli import main\n"
        "opened = []\n"
        "real_open = drive.open_driver\n"
        "def spy(url, **kw):\n"
        "    opened.append(real_open(url, **kw))\n"
        "    return opened[-1]\n"
        "drive.open_driver = spy\n"
        "code = main(['drive', '--driver', 'sim://centre', '--left', '0.3', '--right', '0.3',\n"
        "             '--seconds', '2'])\n"
        "d = opened[0]\n"
        "print(json.dumps({'code': code, 'now': d.clock.now(), 'time_s': d.world.time_s,\n"
        "                  'dt': d.world.physics_dt_s, 'commands': d.commands}))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    try:
        done = subprocess.run([sys.executable, str(script)], cwd=REPO, env=env, text=True,
                              capture_output=True, timeout=120)
    except subprocess.TimeoutExpired:
        pytest.fail("robotctl drive on sim://centre did not return within 120 s")
    assert done.returncode == 0, done.stderr
    out, result = done.stdout.splitlines()
    assert out == "drove left +0.30 right +0.30 for 2 s; stopped"
    r = json.loads(result)
    assert r["code"] == 0
    assert r["now"] == pytest.approx(2.0, abs=r["dt"])
    assert r["time_s"] == pytest.approx(2.0, abs=r["dt"])
    held = [t for t, left, right in r["commands"] if (left, right) == (0.3, 0.3)]
    stops = [t for t, left, right in r["commands"] if (left, right) == (0.0, 0.0)]
    assert held[0] == 0.0 and len(held) == 10  # re-sent every 0.2 s
    assert held == sorted(held) and held[-1] < 2.0
    assert len(held) + len(stops) == len(r["commands"]) and stops
    assert min(stops) == pytest.approx(2.0, abs=r["dt"])


def test_sensors_on_the_simulator_reads_at_the_rate_without_drift(
    capsys: pytest.CaptureFixture[str],
) -> None:
    # 1/30 s is no whole number of 10 ms physics steps: each read lands on the first step at
    # or after its due time k / 30, none skipped, none early, however many
    assert main(["sensors", "--driver", "sim://centre", "--seconds", "3", "--rate", "30",
                 "--json"]) == 0
    times = [json.loads(line)["time_s"] for line in capsys.readouterr().out.splitlines()]
    assert times == pytest.approx([math.ceil(k / 30 / 0.01 - 1e-9) * 0.01 for k in range(90)])


# -- sensors, in process --------------------------------------------------------------------------
def test_sensors_json_prints_one_object_per_read(
    emu: KheperaEmulator, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["sensors", "--driver", emu.url(), "--seconds", "0.3", "--rate", "20",
                 "--json"]) == 0
    lines = capsys.readouterr().out.splitlines()
    readings = [json.loads(line) for line in lines]
    assert 1 <= len(readings) <= 6  # reads are due at 0, 0.05, ... 0.25 s
    assert len(readings) == len(emu.lines("N"))
    for r in readings:
        assert set(r) == SENSOR_KEYS
        assert r["proximity"] == list(PROXIMITY) and r["wheel_speeds"] == [0.0, 0.0]
        assert len(r["odometry"]) == 3 and len(r["ambient"]) == 8
    assert [r["time_s"] for r in readings] == sorted(r["time_s"] for r in readings)
    assert emu.lines()[-1] == "D,0,0"


def test_sensors_prints_readable_lines(
    emu: KheperaEmulator, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["sensors", "--driver", emu.url(), "--seconds", "0.01"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 1
    assert "proximity 10 20 30 40 1023 60 0 80 | ambient 500 " in lines[0]
    assert "wheels +0.000 +0.000 | odometry x +0.0000 m y +0.0000 m" in lines[0]


@pytest.mark.parametrize(("args", "complaint"),
                         [(["--rate", "0"], "--rate: expected reads per second in (0, 1000]"),
                          (["--rate", "5000"], "--rate: expected reads per second"),
                          (["--seconds", "0"], "--seconds: expected a duration in (0, 86400] s"),
                          (["--seconds", "1e300"], "got 1e+300"),
                          (["--seconds", "nan"], "got nan")])
def test_sensors_rejects_bad_values_in_one_line(
    emu: KheperaEmulator, capsys: pytest.CaptureFixture[str], args: list[str], complaint: str
) -> None:
    assert main(["sensors", "--driver", emu.url(), *args]) == 1
    lines = error_lines(capsys.readouterr().err)
    assert len(lines) == 1 and complaint in lines[0]
    assert emu.lines() == []


# -- real processes ---------------------------------------------------------------------------
def start(args: list[str]) -> subprocess.Popen[str]:
    """``python -m robotctl.cli ARGS`` with SIGINT at its default (a KeyboardInterrupt)."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    # a handled SIGINT is reset to the default in the child; an ignored one would stay ignored
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return subprocess.Popen(
            [sys.executable, "-m", "robotctl.cli", *args], cwd=REPO, env=env, text=True,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        )
    finally:
        signal.signal(signal.SIGINT, previous)


def finish(proc: subprocess.Popen[str], timeout_s: float = 20.0) -> tuple[int, str]:
    """Wait for the exit (stdout is drained or closed by the caller); returns (status, stderr)."""
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(10)
        pytest.fail(f"robotctl did not exit within {timeout_s} s")
    return proc.returncode, proc.stderr.read()  # type: ignore[union-attr]


def line_reader(proc: subprocess.Popen[str]) -> queue.Queue[str]:
    lines: queue.Queue[str] = queue.Queue()

    def pump() -> None:
        for line in proc.stdout:  # type: ignore[union-attr]
            lines.put(line)

    threading.Thread(target=pump, daemon=True).start()
    return lines


@pytest.mark.parametrize(("signum", "code", "why"), [(signal.SIGINT, 130, "interrupted"),
                                                     (signal.SIGTERM, 143, "terminated")])
def test_a_signal_mid_drive_stops_the_robot(
    emu: KheperaEmulator, signum: int, code: int, why: str
) -> None:
    proc = start(["drive", "--driver", emu.url(), "--left", "0.5", "--right", "0.5",
                  "--seconds", "60"])
    try:
        emu.wait_for(lambda: "D,5,5" in emu.lines(), timeout_s=30)
        assert emu.speeds == (5, 5)
        proc.send_signal(signum)
        returncode, err = finish(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert returncode == code
    assert f"robotctl drive: {why}; motors stopped" in err and "Traceback" not in err
    assert emu.lines()[-1] == "D,0,0" and emu.speeds == (0, 0)


def test_ctrl_c_ends_sensors_and_stops_the_robot(emu: KheperaEmulator) -> None:
    proc = start(["sensors", "--driver", emu.url(), "--rate", "20"])
    try:
        lines = line_reader(proc)
        for _ in range(2):
            assert "proximity 10 20 30" in lines.get(timeout=30)
        proc.send_signal(signal.SIGINT)
        returncode, err = finish(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert returncode == 130 and "Traceback" not in err
    assert emu.lines()[-1] == "D,0,0"


def test_sensors_ends_quietly_when_its_reader_goes_away(emu: KheperaEmulator) -> None:
    proc = start(["sensors", "--driver", emu.url(), "--json", "--rate", "50"])
    try:
        assert proc.stdout is not None
        ready, _, _ = select.select([proc.stdout], [], [], 30)
        assert ready, "no reading within 30 s"
        json.loads(proc.stdout.readline())  # `robotctl sensors --json | head -n 1`
        proc.stdout.close()
        returncode, err = finish(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert returncode == 0 and err == ""
    assert emu.lines()[-1] == "D,0,0"
