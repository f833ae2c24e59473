"""The control socket's server and client on real Unix sockets: the connection cap, EMFILE from
accept() (in a subprocess with a low file descriptor limit), a dying server thread, the client's
total deadline and answer bound, ``robotctl ctl``'s options and where it looks, ``--version``."""

from __future__ import annotations

import contextlib
import json
import socket
import subprocess
import sys
import threading
import time
from types import SimpleNamespace

import pytest

import robotctl
from robotctl.cli import main
from robotctl.daemon.control import MAX_ANSWER, MAX_CLIENTS, ControlServer, request
from robotctl.daemon.live import ControlFailed, LiveRun
from robotctl.errors import ConfigError
from robotctl.loop.env import LoopConfig
from tests.daemon_harness import REPO


def answer_status(command: str, request: dict | None) -> dict:
    return {"state": "running", "episode": 3, "step": 7, "link": "connected"}


@pytest.fixture
def server(tmp_path):
    with ControlServer(tmp_path / "c.sock", mode=0o660, handle=answer_status) as s:
        yield s


def connect(path, first: bytes = b"") -> socket.socket:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(5)
    s.connect(str(path))
    if first:
        s.sendall(first)
    return s


def test_a_newcomer_closes_the_longest_idle_connection(server):
    idle = [connect(server.path) for _ in range(MAX_CLIENTS)]
    time.sleep(0.2)
    assert request(server.path, "status", timeout_s=2)["episode"] == 3
    assert idle[0].recv(100) == b""  # the oldest idle one was closed to make room
    for s in idle:
        s.close()


def test_beyond_the_cap_of_busy_connections_a_newcomer_is_told_busy(server):
    busy = [connect(server.path, b'{"command"') for _ in range(MAX_CLIENTS)]
    time.sleep(0.2)
    with connect(server.path) as late:
        line = late.recv(4096)
        assert json.loads(line) == {"ok": False,
                                    "error": "busy: too many connections, try again later"}
        assert late.recv(100) == b""
    busy[0].sendall(b': "status"}\n')  # the ones in the middle of a request go on
    assert json.loads(busy[0].recv(4096))["episode"] == 3
    for s in busy:
        s.close()


def test_several_requests_on_one_connection_are_answered_in_order(server):
    with connect(server.path, b'{"command": "status"}\n{"command": "nope"}\n') as s:
        data = b""
        while data.count(b"\n") < 2:
            data += s.recv(4096)
    first, second = (json.loads(x) for x in data.splitlines())
    assert first["ok"] and first["command"] == "status"
    assert second["ok"] is False and "commands: status" in second["error"]


def test_an_over_long_line_gets_one_line_and_the_connection_closes(server):
    with connect(server.path, b"x" * 10_000) as s:
        data = s.recv(4096)
        assert json.loads(data) == {"ok": False, "error": "request longer than 4096 bytes"}
        # closed (reset, as the rest of what it sent was never read)
        with contextlib.suppress(ConnectionResetError):
            assert s.recv(100) == b""
    assert server.alive


EMFILE_SCRIPT = """
import os, resource, sys
from pathlib import Path
from robotctl.daemon.control import ControlServer
resource.setrlimit(resource.RLIMIT_NOFILE, (64, 64))
server = ControlServer(Path(sys.argv[1]), mode=0o660, handle=lambda c, r: {"pid": os.getpid()})
filler = []
try:
    while True:
        filler.append(os.open("/dev/null", os.O_RDONLY))
except OSError:
    pass
print("full", flush=True)
sys.stdin.readline()
for fd in filler:
    os.close(fd)
print("freed", flush=True)
sys.stdin.readline()
print("alive" if server.alive else "dead", flush=True)
server.close()
"""


def test_emfile_from_accept_pauses_accepting_and_the_server_goes_on(tmp_path):
    path = tmp_path / "e.sock"
    proc = subprocess.Popen([sys.executable, "-c", EMFILE_SCRIPT, str(path)], cwd=REPO,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline() == "full\n"
        result: dict = {}
        asker = threading.Thread(target=lambda: result.update(
            request(path, "status", timeout_s=20)))
        asker.start()  # queued in the backlog while every descriptor is taken
        time.sleep(1.0)
        assert not result
        proc.stdin.write("\n")
        proc.stdin.flush()
        assert proc.stdout.readline() == "freed\n"
        asker.join(20)
        assert result.get("pid") == proc.pid
        proc.stdin.write("\n")
        proc.stdin.flush()
        assert proc.stdout.readline() == "alive\n"
        assert proc.wait(10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    err = proc.stderr.read()
    assert "cannot accept a client (Too many open files); pausing 0.1 s" in err
    assert "Traceback" not in err


def test_a_dying_server_thread_is_reported_to_on_failure(tmp_path):
    failed: list[BaseException] = []
    with ControlServer(tmp_path / "f.sock", mode=0o660, handle=answer_status,
                       on_failure=failed.append) as s:
        assert s.alive
        s._sel.close()  # the thread's selector breaks under it: a bug, as far as it can tell
        deadline = time.monotonic() + 5
        while s.alive and time.monotonic() < deadline:
            time.sleep(0.02)
        assert not s.alive and len(failed) == 1 and s.failure is failed[0]


def test_a_failed_control_socket_unwinds_the_control_thread_at_once():
    live = LiveRun(LoopConfig())
    threading.Timer(0.2, live.fail, args=(RuntimeError("boom"),)).start()
    t0 = time.monotonic()
    with pytest.raises(ControlFailed, match="the control socket failed: RuntimeError"):
        live._sleep(30)  # a wait between episodes or for a reset
    assert time.monotonic() - t0 < 1.0


def test_the_loop_time_is_what_the_step_measured_beyond_its_moves():
    live = LiveRun(LoopConfig(action_time_s=0.5, settle_time_s=0.1))
    motion = SimpleNamespace(moved_s=10.0)
    run = SimpleNamespace(env=SimpleNamespace(motion=motion))
    live._moved_s = motion.moved_s
    stages = {"policy": 0.004, "capture": 0.003, "observe": 0.003}

    def step(act_s: float, moved_s: float) -> float:
        motion.moved_s += moved_s
        return live._loop_s(SimpleNamespace(timings={**stages, "act": act_s}), run)

    assert step(0.65, 0.5) == pytest.approx(0.06)  # 50 ms of the action beyond move and settle
    assert step(0.95, 0.8) == pytest.approx(0.06)  # a longer measured move is not loop time
    # a realtime simulator took the time between steps out of this hold: never negative
    assert step(0.45, 0.5) == pytest.approx(0.01)


class FakeDaemon:
    """A socket that answers every connection with ``reply(sock)``: a peer that misbehaves."""

    def __init__(self, path, reply) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.bind(str(path))
        self.sock.listen(4)
        self.reply = reply
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        try:
            conn, _ = self.sock.accept()
        except OSError:
            return
        with conn, contextlib.suppress(OSError):  # OSError: the client went away
            conn.recv(4096)
            self.reply(conn)

    def close(self) -> None:
        self.sock.close()


def trickle(conn: socket.socket) -> None:
    for _ in range(100):  # a byte every 0.1 s, never a newline: each recv gets something
        conn.sendall(b"x")
        time.sleep(0.1)


def endless(conn: socket.socket) -> None:
    chunk = b"y" * 65536
    while True:
        conn.sendall(chunk)


def test_ctl_timeout_is_a_deadline_for_the_whole_exchange(tmp_path, capsys):
    path = tmp_path / "slow.sock"
    fake = FakeDaemon(path, trickle)
    t0 = time.monotonic()
    assert main(["ctl", "status", "--socket", str(path), "--timeout", "1"]) == 1
    took = time.monotonic() - t0
    fake.close()
    assert took < 3.0, f"took {took:.1f} s"
    assert capsys.readouterr().err.strip() == (
        f"robotctl ctl: error: {path}: no answer to 'status' within 1 s")


def test_an_endless_answer_is_an_error_not_unbounded_memory(tmp_path, capsys):
    path = tmp_path / "endless.sock"
    fake = FakeDaemon(path, endless)
    assert main(["ctl", "status", "--socket", str(path), "--timeout", "30"]) == 1
    fake.close()
    assert capsys.readouterr().err.strip() == (
        f"robotctl ctl: error: {path}: the answer to 'status' is longer than {MAX_ANSWER} "
        "bytes; refusing it")


def test_an_answer_that_is_not_a_json_object_is_one_line(tmp_path, capsys):
    path = tmp_path / "list.sock"
    fake = FakeDaemon(path, lambda conn: conn.sendall(b"[1, 2]\n"))
    assert main(["ctl", "status", "--socket", str(path)]) == 1
    fake.close()
    assert capsys.readouterr().err.strip() == (
        f"robotctl ctl: error: {path}: the answer is not a JSON object: b'[1, 2]'")


@pytest.mark.parametrize("value", ["-1", "0", "nan", "inf", "3601", "1e300"])
def test_ctl_timeout_out_of_range_is_one_line(tmp_path, capsys, value):
    assert main(["ctl", "status", "--socket", str(tmp_path / "x.sock"), "--timeout", value]) == 1
    err = capsys.readouterr().err.strip()
    assert err == ("robotctl ctl: error: --timeout: expected seconds > 0 and <= 3600, got "
                   f"{float(value)!r}")


def test_request_checks_its_timeout_too(tmp_path):
    with pytest.raises(ConfigError, match=r"timeout: expected seconds > 0 and <= 3600, got -1"):
        request(tmp_path / "x.sock", "status", timeout_s=-1)


def test_ctl_config_finds_the_socket_its_daemon_table_names(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    for name in ("RUNTIME_DIRECTORY", "STATE_DIRECTORY"):
        monkeypatch.delenv(name, raising=False)
    config = tmp_path / "robot.toml"
    config.write_text('[daemon]\nrun_dir = "myrun"\nsocket = "ctl.sock"\n')
    (tmp_path / "myrun").mkdir()
    with ControlServer(tmp_path / "myrun" / "ctl.sock", mode=0o660, handle=answer_status):
        assert main(["ctl", "status", "--config", str(config)]) == 0
        assert capsys.readouterr().out.startswith("status: running, episode 3, step 7")
        # the same under systemd's variables, as the daemon resolves them
        monkeypatch.setenv("RUNTIME_DIRECTORY", str(tmp_path / "myrun"))
        monkeypatch.chdir("/")
        assert main(["ctl", "status", "--config", str(config)]) == 0
        capsys.readouterr()
    assert main(["ctl", "status", "--config", str(config), "--socket", "x"]) == 1
    assert capsys.readouterr().err.strip() == (
        "robotctl ctl: error: --socket and --config: expected one of them, got both")


def test_ctl_says_every_place_it_looked(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("RUNTIME_DIRECTORY", str(tmp_path / "rt"))
    monkeypatch.delenv("STATE_DIRECTORY", raising=False)
    assert main(["ctl", "status"]) == 1
    assert capsys.readouterr().err.strip() == (
        f"robotctl ctl: error: no control socket at {tmp_path / 'rt' / 'robotctl.sock'}, "
        f"/run/robotctl/robotctl.sock, {tmp_path / 'run' / 'robotctl.sock'} (is robotctl run "
        "running? --config FILE or --socket PATH names it)")
    config = tmp_path / "robot.toml"
    config.write_text('[daemon]\nsocket = "other.sock"\n')
    assert main(["ctl", "status", "--config", str(config)]) == 1
    assert capsys.readouterr().err.strip() == (
        f"robotctl ctl: error: no control socket at {tmp_path / 'rt' / 'other.sock'}, "
        f"/run/robotctl/other.sock, {tmp_path / 'run' / 'other.sock'} (from {config}) (is "
        "robotctl run running? --config FILE or --socket PATH names it)")
    config.write_text('[daemon]\nsocket_mode = 0o666\n')
    assert main(["ctl", "status", "--config", str(config)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"robotctl ctl: error: {config}: ") and "daemon.socket_mode" in err
    assert main(["ctl", "status", "--config", str(tmp_path / "none.toml")]) == 1
    assert capsys.readouterr().err.strip() == (
        f"robotctl ctl: error: {tmp_path / 'none.toml'}: no such configuration file")


def test_version_prints_the_package_version():
    out = subprocess.run([sys.executable, "-m", "robotctl.cli", "--version"], cwd=REPO,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stderr == ""
    assert out.stdout == f"robotctl {robotctl.__version__}\n"

