"""A real ``robotctl run`` daemon on the simulator against hostile control-socket clients: one
that never reads, one that never ends its line, a deeply nested line, a flood of connections
under a low file descriptor limit; and the example config as a user runs it."""

from __future__ import annotations

import resource
import socket
import subprocess
import sys
import time

from robotctl.daemon.control import MAX_LINE, request
from tests.daemon_harness import FAST, REPO, Daemon


def never_reads(path) -> socket.socket:
    """A client that asks and asks and never reads an answer (its buffers fill)."""
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.connect(str(path))
    s.setblocking(False)
    line = b'{"command": "status"}\n'
    try:
        for _ in range(5000):
            s.send(line)
    except BlockingIOError:
        pass  # the daemon stopped reading it: its answers are not taken
    return s


def never_ends_its_line(path) -> socket.socket:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.connect(str(path))
    s.sendall(b'{"command": "sta')
    return s


def test_a_client_that_never_reads_or_never_ends_its_line_blocks_nobody(tmp_path):
    with Daemon(tmp_path, FAST) as d:
        d.wait_ready()
        hostile = [never_reads(d.socket), never_ends_its_line(d.socket)]
        hostile.append(never_reads(d.socket))
        took = []
        for _ in range(20):
            t0 = time.monotonic()
            assert request(d.socket, "status", timeout_s=1.0)["ok"]
            took.append(time.monotonic() - t0)
        assert max(took) < 1.0, took
        assert d.proc.poll() is None
        took = d.terminate()
        for s in hostile:
            s.close()
        assert d.proc.returncode == 0, d.stderr()
        assert took < 2.0, f"SIGTERM took {took:.2f} s"
        assert "Traceback" not in d.stderr()


def test_a_line_left_unfinished_is_closed_with_one_line(tmp_path):
    with Daemon(tmp_path, FAST) as d:
        d.wait_ready()
        s = never_ends_its_line(d.socket)
        s.settimeout(30)
        answer = s.recv(4096)  # REQUEST_TIMEOUT_S later
        assert b"request not completed within 5 s" in answer and answer.endswith(b"\n")
        assert s.recv(4096) == b""  # then closed
        s.close()
        d.terminate()
        assert d.proc.returncode == 0


FD_LIMIT = 64


def low_fd_limit() -> None:
    resource.setrlimit(resource.RLIMIT_NOFILE, (FD_LIMIT, FD_LIMIT))


def test_a_nested_line_and_1100_connections_leave_ctl_stop_working(tmp_path):
    with Daemon(tmp_path, FAST, preexec_fn=low_fd_limit) as d:
        d.wait_ready()
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.settimeout(5)
            s.connect(str(d.socket))
            s.sendall(b"[" * (MAX_LINE - 1) + b"\n")
            answer = s.recv(4096)
        assert b'"ok": false' in answer and b"nested too deeply" in answer
        held = []
        for _ in range(1100):
            c = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            c.setblocking(False)
            try:
                c.connect(str(d.socket))
            except (BlockingIOError, ConnectionRefusedError):  # the backlog is full
                c.close()
                continue
            held.append(c)
            if len(held) >= 200:  # the test's own descriptors stay modest
                held.pop(0).close()
        assert request(d.socket, "status", timeout_s=2.0)["ok"]  # while 200 are still held
        t0 = time.monotonic()
        assert request(d.socket, "stop", timeout_s=2.0)["stopping"] is True
        assert time.monotonic() - t0 < 2.0, "ctl stop was not answered within 2 s"
        d.proc.wait(30)  # the shutdown itself is timed by the SIGTERM tests
        for c in held:
            c.close()
        assert d.proc.returncode == 0, d.stderr()
        assert "stopped by stop command" in d.stderr()
        assert "Traceback" not in d.stderr()


def test_the_example_config_run_here_is_found_by_ctl_and_its_loop_time_is_not_negative(
        tmp_path):
    config = (REPO / "systemd" / "robotctl.toml").read_text()
    with Daemon(tmp_path, config, systemd_dirs=False) as d:
        d.wait_ready()
        assert d.socket == tmp_path / "run" / "robotctl.sock" and d.socket.exists()
        seen: dict[tuple[int, int], float] = {}
        deadline = time.monotonic() + 60
        while len(seen) < 12 and time.monotonic() < deadline:
            s = d.status()
            if s.get("last_loop_ms") is not None:
                seen[s["episode"], s["step"]] = s["last_loop_ms"]
            time.sleep(0.1)
        assert len(seen) >= 12, seen
        assert min(seen.values()) >= 0.0, seen
        assert d.status()["loop_p99_ms"] >= 0.0
        # a user in the same directory, with no systemd variables, finds it with no option
        env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": str(REPO)}
        out = subprocess.run([sys.executable, "-m", "robotctl.cli", "ctl", "status"], cwd=tmp_path,
                             env=env, capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, out.stderr
        assert out.stdout.startswith("status: running, episode ")
        d.terminate()
        assert d.proc.returncode == 0, d.stderr()


# the server thread's accept() meets a bug: the daemon must not drive on with nobody able to stop it
BROKEN_ACCEPT = """
import sys
from robotctl.daemon.control import ControlServer
def broken(self):
    raise RuntimeError("injected")
ControlServer._accept = broken
from robotctl.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_a_dead_control_thread_stops_the_robot_and_fails_the_daemon(tmp_path):
    with Daemon(tmp_path, FAST, entry=("-c", BROKEN_ACCEPT)) as d:
        d.wait_ready()
        d.wait_for("an episode", lambda: len(d.episodes()) >= 1, 30)
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.connect(str(d.socket))  # queued; the thread dies accepting it
            t0 = time.monotonic()
            d.proc.wait(30)
        assert time.monotonic() - t0 < 2.0
        assert d.proc.returncode == 1
        err = d.stderr()
        assert "the server thread failed: RuntimeError('injected')" in err  # with its traceback
        assert err.strip().splitlines()[-1] == (
            f"robotctl run: error: {d.socket}: the control socket failed: "
            "RuntimeError('injected'); motors stopped, store flushed, checkpoint written")
    assert d.episodes()[-1]["outcome"] == "interrupted"  # the episode it was in is kept
