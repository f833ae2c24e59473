"""``robotctl run`` on real links with replayed camera frames: a Khepera II emulator on a pty,
a Thymio through the real stack (dbus-daemon, asebaplayground, asebamedulla) whose medulla is
restarted under it, and a Thymio over its own wire (``thymio+tcp``) whose playground is killed
and started again under it."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from drivers import open_driver
from drivers.aseba import AsebaLink
from drivers.thymio_direct import TcpTransport
from robotctl.vision import ColourClassifier
from tests.aseba_stack import require_components, running_stack
from tests.aseba_tap import Playground
from tests.daemon_harness import Daemon
from tests.khepera_emulator import KheperaEmulator


@pytest.fixture
def frames(tmp_path):
    """Ten raw I420 frames of the red patch around the image centre, and a classifier file."""
    folder = tmp_path / "frames"
    folder.mkdir()
    with open_driver("sim://centre?seed=5") as sim:
        for i in range(10):
            pose = (2.0 + 0.03 * i, 1.8 + 0.02 * i, 0.4 * i)
            (folder / f"{i:03d}.i420").write_bytes(
                sim.camera.renderer.render(pose).tobytes())
        clf = ColourClassifier.fit(sim.calibration_samples(["red"]))
    clf.save(tmp_path / "colours.npz")
    return folder, tmp_path / "colours.npz"


def config(driver: str, frames: tuple[Path, Path]) -> str:
    folder, clf = frames
    return f"""
[run]
episodes = 100000
driver = "{driver}"
camera = "replay:{folder}"
classifier = "{clf}"
[loop]
action_time_s = 0.05
[centre]
steps_per_episode = 6
[daemon]
reset_timeout_s = 0.5
reconnect_min_s = 0.2
reconnect_max_s = 1.0
"""


def test_khepera_daemon_asks_for_resets_drives_and_stops_on_sigterm(tmp_path, frames):
    with KheperaEmulator() as emu, Daemon(tmp_path, config(emu.url(timeout_s=0.5), frames)) as d:
        d.wait_ready()
        d.wait_for("a reset prompt", lambda: d.status().get("waiting_reset"), 30)
        prompt = d.status()["waiting_reset"]
        assert prompt.startswith("episode ") and "put the robot on the start mark" in prompt
        answer = d.ctl("reset-done")
        assert answer["ok"], answer
        d.wait_for("two episodes", lambda: len(d.episodes()) >= 2, 60)
        assert d.terminate() < 2.0
        assert d.proc.returncode == 0, d.stderr()
        speeds = emu.lines("D")
    assert any(line != "D,0,0" for line in speeds), "it never drove"
    assert speeds[-1] == "D,0,0", "SIGTERM must leave the robot stopped"


def test_thymio_daemon_survives_a_medulla_restart_and_stops_on_sigterm(tmp_path, frames):
    require_components("dbus-daemon", "asebaplayground", "asebamedulla")
    with running_stack(tmp_path / "aseba") as stack:
        cfg = config(stack.url(), frames)
        with Daemon(tmp_path / "d", cfg, env=stack.env) as d:
            d.wait_ready(90)
            d.wait_for("an episode", lambda: len(d.episodes()) >= 1, 90)
            stack.stop_medulla()
            d.wait_for("the lost link", lambda: "robot link lost" in d.stderr()
                       or "cannot open the robot link" in d.stderr(), 30)
            assert d.proc.poll() is None  # the daemon stays up
            assert d.status()["link"] == "down"
            stack.start_medulla()
            before = len(d.episodes())
            d.wait_for("reconnected", lambda: d.status()["link"] == "connected", 60)
            d.wait_for("episodes after the restart", lambda: len(d.episodes()) > before + 1, 90)
            time.sleep(0.3)
            assert d.terminate() < 2.0
            assert d.proc.returncode == 0, d.stderr()
        targets = (stack.peer.get("motor.left.target")[0],
                   stack.peer.get("motor.right.target")[0])
    assert targets == (0, 0), "SIGTERM must leave the Thymio stopped"
    rows = d.episodes()
    assert [e["index"] for e in rows] == list(range(len(rows)))  # one run, carried on


def test_thymio_tcp_daemon_survives_a_playground_restart_and_stops_on_sigterm(tmp_path, frames):
    (tmp_path / "aseba").mkdir()
    playground = Playground(tmp_path / "aseba")
    try:
        cfg = config(playground.url(watchdog_ms=500), frames).replace(
            "reconnect_min_s = 0.2", "reconnect_min_s = 0.5").replace(  # the playground's pace
            "steps_per_episode = 6", "steps_per_episode = 40")  # the kill lands mid-episode
        with Daemon(tmp_path / "d", cfg) as d:
            d.wait_ready(90)
            d.wait_for("an episode", lambda: len(d.episodes()) >= 1, 90)
            d.wait_for("steps into the next", lambda: d.status().get("episode", 0) >= 1
                       and d.status().get("step", 0) >= 3, 60)
            playground.kill()  # mid-episode: the robot vanishes
            d.wait_for("the lost link", lambda: "robot link lost" in d.stderr(), 30)
            assert d.proc.poll() is None  # the daemon stays up
            assert d.status()["link"] == "down"
            playground.restart()
            before = len(d.episodes())
            d.wait_for("reconnected", lambda: d.status()["link"] == "connected", 60)
            d.wait_for("episodes after the restart", lambda: len(d.episodes()) > before + 1, 90)
            assert d.terminate() < 2.0
            assert d.proc.returncode == 0, d.stderr()
        playground.wait_no_client()
        link = AsebaLink(TcpTransport("127.0.0.1", playground.port, 2.0))  # not a driver:
        try:  # opening one would zero the targets itself
            assert link.list_nodes(2.0) == {1: 5}
            targets = link.get_variables(1, 57, 2, timeout_s=2)  # motor.{left,right}.target
        finally:
            link.close()
    finally:
        playground.close()
    assert targets == (0, 0), "SIGTERM must leave the Thymio stopped"
    rows = d.episodes()
    assert [e["index"] for e in rows] == list(range(len(rows)))  # one run, carried on
    assert "disconnected" in [e["outcome"] for e in rows], "the cut episode is recorded"
