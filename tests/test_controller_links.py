"""The controller with a real robot link and a recorded camera: a Khepera II emulator on a pty
and rendered I420 frames replayed from files, through the real classifier and learner thread."""

from __future__ import annotations

import contextlib

import numpy as np
import pytest

from drivers import DriverDisconnected, open_driver
from robotctl.clock import RealClock
from robotctl.explore import make_explorer
from robotctl.learners import make_learner
from robotctl.learning import LearnerThread
from robotctl.loop import Controller, LoopConfig
from robotctl.simrun import calibrate_from_renderer
from robotctl.tasks import CentreConfig, CentreTask
from robotctl.vision.cameras import ReplayCamera
from sim_backend.camera import CeilingRenderer
from sim_backend.scenarios import SCENARIOS
from tests.khepera_emulator import Fault, KheperaEmulator


@pytest.fixture
def frames(tmp_path):
    """Ten raw I420 frames of the red patch seen from poses around it, and a classifier."""
    scenario = SCENARIOS["centre"]
    renderer = CeilingRenderer(scenario.camera, scenario.patches, seed=5)
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(10):
        pose = (2.0 + 0.03 * i, 1.8 + 0.02 * i, 0.4 * i)
        (folder / f"{i:03d}.i420").write_bytes(renderer.render(pose).tobytes())
    return folder, calibrate_from_renderer(renderer, ("red",))


def controller(driver, camera, classifier, thread, steps=6):
    return Controller(
        driver=driver, camera=camera, classifier=classifier,
        task=CentreTask(CentreConfig(steps_per_episode=steps), (320, 240)), learner=thread,
        explorer=make_explorer(), clock=RealClock(), rng=np.random.default_rng(0),
        config=LoopConfig(action_time_s=0.05), place=lambda placement: None,
    )


@contextlib.contextmanager
def serial_robot(frames):
    """A Khepera emulator on a pty, its driver, a replay camera and a running learner thread,
    wired into a Controller; yields (emulator, controller, learner thread)."""
    folder, classifier = frames
    with KheperaEmulator() as emu, open_driver(emu.url(timeout_s=0.5)) as driver, \
            ReplayCamera(folder, loop=True, size=(320, 240)) as camera, \
            LearnerThread(make_learner("wirefit", 2, 2, seed=0), lockstep=False) as thread:
        yield emu, controller(driver, camera, classifier, thread), thread


def test_stop_and_go_on_a_serial_robot_with_replayed_frames(frames):
    with serial_robot(frames) as (emu, ctl, thread):
        results = ctl.run(2)
    assert [r.steps for r in results] == [6, 6]
    assert all(0 < r.final_distance < 0.5 for r in results)
    assert thread.offered == 12 and thread.learned + thread.dropped == 12
    speeds = emu.lines("D")
    # every action is a drive command followed by a stop; the run and close() end stopped
    actions = [i for i, line in enumerate(speeds) if line != "D,0,0"]
    assert len(actions) >= 10  # a random action may round to 0,0 in Khepera units
    assert all(speeds[i + 1] == "D,0,0" for i in actions)
    assert speeds[-1] == "D,0,0"


def test_lost_link_ends_the_run_with_a_driver_error_naming_the_port(frames):
    with serial_robot(frames) as (emu, ctl, _):
        # the robot goes away after the first episode, at the next sensor read
        with pytest.raises(DriverDisconnected, match=emu.path):
            ctl.run(3, on_episode=lambda e: emu.inject(Fault("hangup", letter="N")))
        assert emu.hung_up.is_set()
        assert emu.lines("D")[-1] == "D,0,0"  # it had stopped after its last action
