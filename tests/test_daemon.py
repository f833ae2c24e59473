"""``robotctl run`` on the simulator: systemd notifications, the control socket, SIGTERM,
kill -9 and resume, a corrupt checkpoint, socket ownership; a real subprocess each time."""

from __future__ import annotations

import json
import os
import signal
import socket
import sqlite3
import time

import pytest

from robotctl.cli import main
from robotctl.errors import ControlError
from robotctl.runs.store import RunStore
from tests.daemon_harness import FAST, Daemon


def integrity(d: Daemon) -> str:
    with sqlite3.connect(d.run_dir / "run.db") as db:
        return db.execute("PRAGMA integrity_check").fetchone()[0]


def test_ready_watchdog_status_control_and_sigterm(tmp_path, capsys):
    with Daemon(tmp_path, FAST) as d:
        d.wait_ready()
        ready_at = next(t for t, n in d.notes if n == "READY=1")
        d.wait_for("three watchdog pings", lambda: sum(
            n == "WATCHDOG=1" and t > ready_at for t, n in d.notes) >= 3, 30)
        pings = [t for t, n in d.notes if n == "WATCHDOG=1" and t > ready_at]
        gaps = sorted(b - a for a, b in zip(pings, pings[1:], strict=False))
        # WATCHDOG_USEC 0.4 s: a ping every 0.2 s from the loop, not one per episode
        assert 0.15 < gaps[len(gaps) // 2] < 0.6, gaps
        d.wait_for("STATUS with an episode", lambda: any(
            n.startswith("STATUS=running: episode") for _, n in d.notes), 30)

        s = d.status()
        assert s["ok"] and s["state"] == "running" and s["link"] == "connected"
        assert {"episode", "step", "drop_rate", "last_loop_ms", "learner"} <= set(s)
        assert d.ctl("pause")["paused"] is True
        d.wait_for("paused", lambda: d.status()["state"] == "paused", 10)
        before = d.status()["learner"]["offered"]
        time.sleep(0.5)
        assert d.status()["learner"]["offered"] == before  # no step while paused
        assert d.ctl("resume")["paused"] is False
        d.wait_for("steps after resume", lambda: d.status()["learner"]["offered"] > before, 10)
        assert main(["ctl", "status", "--socket", str(d.socket)]) == 0
        line = capsys.readouterr().out.strip()
        assert line.startswith("status: running, episode ") and "link connected" in line
        assert main(["ctl", "status", "--json", "--socket", str(d.socket)]) == 0
        assert json.loads(capsys.readouterr().out)["ok"] is True
        refused = d.ctl("reset-done")  # the simulator resets itself: nothing to confirm
        assert refused["ok"] is False and "not waiting" in refused["error"]
        d.wait_for("an episode", lambda: len(d.episodes()) >= 1, 30)

        took = d.terminate()
        assert d.proc.returncode == 0, d.stderr()
        assert took < 2.0, f"SIGTERM took {took:.2f} s"
        err = d.stderr()
        assert "stopped by signal; motors stopped" in err and "Traceback" not in err
        assert any(n == "STOPPING=1" for _, n in d.notes)
    rows = d.episodes()
    # the episode SIGTERM cut short (if it landed inside one) is kept as "interrupted": every
    # experience the robot had belongs to a recorded episode
    assert all(e["outcome"] != "interrupted" for e in rows[:-1])
    with RunStore.open(d.run_dir / "run.db") as store:
        assert store.counts()["experiences"] == sum(e["steps"] for e in rows)
        assert store.counts()["episodes"] == len(rows)
    assert integrity(d) == "ok" and not d.socket.exists()


def test_kill_9_then_restart_resumes_and_the_episode_counter_continues(tmp_path):
    with Daemon(tmp_path, FAST) as d:
        d.wait_ready()
        d.wait_for("two episodes", lambda: len(d.episodes()) >= 2, 60)
        d.terminate(signal.SIGKILL)
    kept = len(d.episodes())
    assert integrity(d) == "ok"
    with Daemon(tmp_path, FAST) as d2:
        d2.wait_ready()
        d2.wait_for("resume line", lambda: "resumed the run in" in d2.stderr(), 30)
        assert f"after {kept} episodes" in d2.stderr() or (
            f"after {kept + 1} episodes" in d2.stderr())  # killed between checkpoint and summary
        d2.wait_for("a later episode", lambda: len(d2.episodes()) > kept + 1, 60)
        d2.terminate()
        assert d2.proc.returncode == 0
    rows = d2.episodes()
    assert [e["index"] for e in rows] == list(range(len(rows)))
    assert integrity(d2) == "ok"


def test_a_corrupt_checkpoint_is_reported_and_the_previous_one_used(tmp_path):
    with Daemon(tmp_path, FAST) as d:
        d.wait_ready()
        d.wait_for("three episodes", lambda: len(d.episodes()) >= 3, 60)
        d.terminate()
    ckpt = d.run_dir / "checkpoint.npz"
    ckpt.write_bytes(ckpt.read_bytes()[: ckpt.stat().st_size // 2])
    with Daemon(tmp_path, FAST) as d2:
        d2.wait_ready()
        d2.wait_for("resume line", lambda: "resumed the run in" in d2.stderr(), 30)
        err = d2.stderr()
        assert "checkpoint.npz: not a robotctl checkpoint or corrupt" in err
        assert "(checkpoint.prev.npz)" in err
        d2.terminate()
        assert d2.proc.returncode == 0


def test_a_socket_path_that_is_not_ours_is_refused(tmp_path):
    runtime = tmp_path / "runtime"
    runtime.mkdir()
    (runtime / "robotctl.sock").write_text("not a socket")
    with Daemon(tmp_path, FAST) as d:
        d.proc.wait(60)
        assert d.proc.returncode == 1
        lines = d.stderr().strip().splitlines()
    assert lines[-1].startswith("robotctl run: error: ") and "robotctl.sock" in lines[-1]
    assert "not this user's socket" in lines[-1]


def test_a_socket_owned_by_another_user_is_refused_by_the_daemon(tmp_path):
    runtime = tmp_path / "runtime"
    runtime.mkdir()
    path = runtime / "robotctl.sock"
    with socket.socket(socket.AF_UNIX) as s:
        s.bind(str(path))
    os.chown(path, 65534, 65534)  # nobody: the tests run as root
    with Daemon(tmp_path, FAST) as d:
        d.proc.wait(60)
        assert d.proc.returncode == 1
        assert "not this user's socket" in d.stderr()


def test_the_client_refuses_a_socket_everyone_may_write(tmp_path):
    with Daemon(tmp_path, FAST) as d:
        d.wait_ready()
        assert stat_mode(d.socket) == 0o660
        os.chmod(d.socket, 0o666)
        with pytest.raises(ControlError, match="writable by everyone"):
            d.status()
        os.chmod(d.socket, 0o660)
        assert d.status()["ok"]
        d.terminate()


def test_invalid_config_is_refused_before_anything_opens(tmp_path):
    with Daemon(tmp_path, FAST + "[daemon]\nsocket_mode = 0o666\n") as d:
        d.proc.wait(60)
        assert d.proc.returncode == 1
        line = d.stderr().strip().splitlines()[-1]
    assert "daemon.socket_mode" in line and "robotctl.toml" in line
    assert not (tmp_path / "state" / "run").exists()


def stat_mode(path) -> int:
    return os.stat(path).st_mode & 0o777


def test_ctl_without_a_daemon_is_a_one_line_error(tmp_path, capsys):
    assert main(["ctl", "status", "--socket", str(tmp_path / "none.sock")]) == 1
    err = capsys.readouterr().err.strip()
    assert err == (f"robotctl ctl: error: {tmp_path / 'none.sock'}: no control socket "
                   "(is robotctl run running?)")
