"""The controller with a real robot link and a recorded camera: a Khepera II emulator on a pty
and rendered I420 frames replayed from files, through the real classifier and learner thread."""

from __future__ import annotations

import contextlib
import io

import pytest

from drivers import DriverDisconnected, open_driver
from drivers.clock import RealClock
from robotctl.learners import make_learner
from robotctl.loop.controller import Controller
from robotctl.loop.env import LoopConfig, PromptResetter, RobotEnv
from robotctl.loop.explore import make_explorer
from robotctl.loop.learner_thread import LearnerThread
from robotctl.tasks import CentreConfig, CentreTask
from robotctl.vision import ColourClassifier
from robotctl.vision.cameras import ReplayCamera
from tests.khepera_emulator import Fault, KheperaEmulator


@pytest.fixture
def frames(tmp_path):
    """Ten raw I420 frames of the red patch seen from poses around it, and a classifier."""
    with open_driver("sim://centre?seed=5") as sim:
        renderer = sim.camera.renderer
        folder = tmp_path / "frames"
        folder.mkdir()
        for i in range(10):
            pose = (2.0 + 0.03 * i, 1.8 + 0.02 * i, 0.4 * i)
            (folder / f"{i:03d}.i420").write_bytes(renderer.render(pose).tobytes())
        return folder, ColourClassifier.fit(sim.calibration_samples(["red"]))


def controller(driver, camera, classifier, thread, steps=6):
    """A Controller on a real link: the tester "presses Enter" at each start prompt."""
    config = LoopConfig(action_time_s=0.05)
    env = RobotEnv(
        driver=driver, task=CentreTask(CentreConfig(steps_per_episode=steps), (320, 240),
                                       config.action_time_s),
        clock=RealClock(), resetter=PromptResetter(io.StringIO("\n" * 10), io.StringIO()),
        camera=camera, classifier=classifier, config=config,
    )
    return Controller(env=env, learner=thread, explorer=make_explorer(), seed=0)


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
    assert not emu.lines("N"), "the centre task senses no proximity: no read per step"


def test_lost_link_ends_the_run_with_a_driver_error_naming_the_port(frames):
    with serial_robot(frames) as (emu, ctl, _):
        # the robot goes away after the first episode, at the next wheel command
        with pytest.raises(DriverDisconnected, match=emu.path):
            ctl.run(3, on_episode=lambda e: emu.inject(Fault("hangup", letter="D")))
        assert emu.hung_up.is_set()
        assert emu.lines("D")[-1] == "D,0,0"  # it had stopped after its last action
