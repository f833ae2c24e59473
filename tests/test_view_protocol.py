"""The control socket's view commands (snapshot, episodes) on a real daemon, ``robotctl run
--confirm-resets`` on the simulator, and ``robotctl sim --view``: real subprocesses."""

from __future__ import annotations

import base64
import os
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

from robotctl.daemon.control import MAX_LINE, encode_request, request
from robotctl.errors import ConfigError
from tests.daemon_harness import FAST, REPO, Daemon


def test_snapshot_and_episodes_on_a_running_daemon(tmp_path):
    with Daemon(tmp_path, FAST) as d:
        d.wait_ready()
        d.wait_for("two episodes", lambda: len(d.episodes()) >= 2, 60)
        assert d.ctl("snapshot")["view"] is None  # nobody asked before: nothing encoded yet
        d.wait_for("a view", lambda: d.ctl("snapshot")["view"] is not None, 10)
        snap = d.ctl("snapshot")
        assert snap["ok"] and snap["state"] == "running" and snap["link"] == "connected"
        view = snap["view"]
        assert {"seq", "episode", "step", "state", "action", "random", "centroids", "frame",
                "frame_seq", "live", "value"} <= set(view)
        image = cv2.imdecode(np.frombuffer(base64.b64decode(view["frame"]["jpeg"]), np.uint8),
                             cv2.IMREAD_COLOR)
        assert image.shape == (240, 320, 3)
        assert len(view["value"]["q"]) == 21 * 21 and len(view["value"]["wires"]) == 8
        # a newer step, encoded on demand (waited for: an emulated, loaded step can take 0.2 s)
        d.wait_for("a newer view", lambda: d.ctl("snapshot")["view"]["seq"] > view["seq"], 10)

        assert d.ctl("pause")["paused"]
        d.wait_for("paused", lambda: d.status()["state"] == "paused", 10)
        time.sleep(0.6)  # the feed encodes the last decision before the pause
        held = d.ctl("snapshot")["view"]
        time.sleep(0.2)
        again = d.ctl("snapshot")["view"]
        assert (again["seq"], again["frame_seq"]) == (held["seq"], held["frame_seq"])  # no step
        d.ctl("resume")

        episodes = request(d.socket, "episodes", since=0)
        assert episodes["ok"] and episodes["total"] >= 2
        assert [e["index"] for e in episodes["episodes"]] == list(range(episodes["total"]))
        assert {"final_distance", "explore_p", "outcome"} <= set(episodes["episodes"][0])
        tail = request(d.socket, "episodes", since=1)
        assert tail["episodes"][0]["index"] == 1
        bad = request(d.socket, "episodes", since=-1)
        assert bad["ok"] is False and "since" in bad["error"]
        with pytest.raises(ConfigError, match=f"longer than {MAX_LINE} bytes"):
            encode_request("episodes", pad="x" * MAX_LINE)
        d.terminate()
        assert d.proc.returncode == 0, d.stderr()


def test_confirm_resets_makes_the_simulator_wait_for_reset_done(tmp_path):
    with Daemon(tmp_path, FAST, args=("--confirm-resets",)) as d:
        d.wait_ready()
        d.wait_for("a reset prompt", lambda: d.status().get("waiting_reset"), 30)
        status = d.status()
        assert status["state"] == "waiting for reset"
        assert status["waiting_reset"].startswith("episode 1: put the robot")
        time.sleep(0.3)
        assert "learner" not in d.status()  # no step before the answer
        answer = d.ctl("reset-done")
        assert answer["ok"], answer
        d.wait_for("the next prompt", lambda: (d.status().get("waiting_reset") or "").startswith(
            "episode 2"), 30)
        assert d.status()["learner"]["offered"] == 15  # one whole episode of 15 steps
        assert d.episodes()[0]["steps"] == 15
        d.terminate()
        assert d.proc.returncode == 0


def test_sim_view_serves_the_same_control_socket(tmp_path):
    config = tmp_path / "fast.toml"
    config.write_text(FAST.replace("episodes = 100000", "episodes = 1000"))
    sock = tmp_path / "sim.sock"
    err = tmp_path / "sim.log"
    with err.open("wb") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "robotctl.cli", "sim", "--config", str(config), "--out",
             str(tmp_path / "run"), "--view", "--socket", str(sock)],
            stdout=subprocess.DEVNULL, stderr=log, env={**os.environ, "PYTHONPATH": str(REPO)})
    try:
        deadline = time.monotonic() + 60
        while not (sock.exists() and (request(sock, "snapshot").get("view"))):
            assert proc.poll() is None and time.monotonic() < deadline, err.read_text()
            time.sleep(0.05)
        assert oct(os.stat(sock).st_mode & 0o777) == "0o660"
        assert f"robotctl view --socket {sock}" in err.read_text()
        assert request(sock, "pause")["paused"] is True
        deadline = time.monotonic() + 10
        while request(sock, "status")["state"] != "paused":
            assert time.monotonic() < deadline
            time.sleep(0.05)
        assert request(sock, "resume")["paused"] is False
        assert request(sock, "reset-done")["ok"] is False  # the simulator resets itself
        assert request(sock, "stop")["stopping"] is True
        assert proc.wait(30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert "stopped by the stop command; motors stopped" in err.read_text()
    assert not sock.exists()
