"""RobotEnv on the simulator: the stop-then-sense order, starts, episodes, moves by odometry,
the reset protocol on a real robot."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest

from drivers import open_driver
from robotctl.errors import ConfigError, DriverTimeout
from robotctl.loop.env import LoopConfig, PromptResetter, RobotEnv, SimResetter
from robotctl.tasks import CentreConfig, CentreTask, Senses, Start
from robotctl.tasks.motion import Motion
from robotctl.vision import ColourClassifier


class SensingCentre(CentreTask):
    """The centre task, also reading odometry every step (so sensor reads happen too)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.senses = Senses(colours=self.senses.colours, sensors=("odometry",))


def make_env(driver, task_cls=CentreTask, *, settle_s=0.0, steps=5, seed=0, action_s=0.3):
    sim = driver.simulation
    task = task_cls(CentreConfig(steps_per_episode=steps), sim.camera.size, action_s)
    return RobotEnv(
        driver=driver, task=task, clock=sim.clock, resetter=SimResetter(sim),
        camera=sim.camera, classifier=ColourClassifier.fit(sim.calibration_samples()),
        config=LoopConfig(action_time_s=action_s, settle_time_s=settle_s), seed=seed,
    )


def test_every_capture_and_read_follows_a_stop_and_the_settle_time():
    settle = 0.05
    with open_driver("sim://centre?seed=1") as driver:
        env = make_env(driver, SensingCentre, settle_s=settle)
        env.reset()
        for action in ([0.8, 0.3], [-0.5, 0.5], [1.0, 1.0], [0.2, -0.9]):
            env.step(np.array(action))
        events = list(driver.events)
    sensing = [i for i, e in enumerate(events) if e.kind in ("capture", "read")]
    assert len([i for i in sensing if events[i].kind == "capture"]) == 5  # reset + 4 steps
    assert len([i for i in sensing if events[i].kind == "read"]) == 5
    moved = False
    for i in sensing:
        commands = [e for e in events[:i] if e.kind == "wheels"]
        assert commands and commands[-1].wheels == (0.0, 0.0), "sensed while driving"
        stopped_for = events[i].time_s - commands[-1].time_s
        if len(commands) > 1:  # every step's sensing waits the settle time after its stop
            moved = True
            assert stopped_for == pytest.approx(settle, abs=1e-9) or stopped_for > settle
    assert moved


def test_a_step_drives_the_action_for_the_action_time_then_stops():
    with open_driver("sim://centre?seed=1") as driver:
        env = make_env(driver, action_s=0.3)
        env.reset()
        before = len(driver.commands)
        env.step(np.array([0.5, 0.5]))
        commands = driver.commands[before:]
    assert [c[1:] for c in commands] == [(0.5, 0.5), (0.0, 0.0)]
    assert commands[1][0] - commands[0][0] == pytest.approx(0.3)


def test_step_stops_the_robot_even_when_the_action_fails():
    class Failing(CentreTask):
        def act(self, action, motion):
            motion.driver.set_wheels(0.7, 0.7)
            raise DriverTimeout("boom")

    with open_driver("sim://centre") as driver:
        env = make_env(driver, Failing)
        env.reset()
        with pytest.raises(DriverTimeout):
            env.step(np.array([0.1, 0.1]))
        assert driver.commands[-1][1:] == (0.0, 0.0)


def test_episodes_truncate_at_the_step_limit_and_follow_gymnasiums_convention():
    with open_driver("sim://centre") as driver:
        env = make_env(driver, steps=3)
        state, info = env.reset(seed=4)
        assert state.shape == (2,) and info["episode"] == 0 and not info["terminal"]
        assert info["distance"] == pytest.approx(0.25, abs=0.01)  # the start distance
        flags = [env.step(np.array([0.05, -0.05]))[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]


def test_losing_the_patch_terminates_with_the_penalty():
    with open_driver("sim://centre") as driver:
        env = make_env(driver, steps=50, action_s=1.0)
        env.reset()
        for _ in range(50):  # full speed ahead leaves the patch behind
            _, reward, terminated, truncated, info = env.step(np.array([1.0, 1.0]))
            if terminated:
                break
    assert terminated and not truncated and reward == -1.0 and info["outcome"] == "lost"


def test_same_seed_same_starts_and_frames_other_seed_other_starts():
    def starts(seed):
        with open_driver("sim://centre?seed=0") as driver:
            env = make_env(driver)
            first = env.reset(seed=seed)
            return [first[0]] + [env.reset()[0] for _ in range(5)], driver.pose

    a, b, c = starts(3), starts(3), starts(4)
    assert all(np.array_equal(x, y) for x, y in zip(a[0], b[0], strict=True)) and a[1] == b[1]
    assert not all(np.array_equal(x, y) for x, y in zip(a[0], c[0], strict=True))


def test_episode_option_starts_that_episode_as_in_a_continuous_run():
    with open_driver("sim://centre") as driver:
        env = make_env(driver, seed=2)
        states = [env.reset()[0] for _ in range(4)]
        again = env.reset(options={"episode": 2})[0]
    np.testing.assert_array_equal(again, states[2])


class Forward(CentreTask):
    """A discrete move: forward 0.10 m, completed by odometry."""

    def act(self, action, motion: Motion):
        x0, y0, _ = motion.driver.read().odometry
        self.reading = motion.drive_until(
            0.5, 0.5, lambda s: math.hypot(s.odometry[0] - x0, s.odometry[1] - y0) >= 0.10,
            timeout_s=5.0, poll_s=0.01)


def test_a_move_completed_by_odometry_stops_at_its_distance():
    with open_driver("sim://centre") as driver:
        env = make_env(driver, Forward)
        env.reset()
        x0, y0, _ = driver.pose
        env.step(np.zeros(2))
        x1, y1, _ = driver.pose
        assert driver.commands[-1][1:] == (0.0, 0.0)
    # 0.5 * 0.20 m/s = 0.1 m/s: one 10 ms poll overshoots at most 1 mm
    assert 0.10 <= math.hypot(x1 - x0, y1 - y0) <= 0.1015


def test_a_move_that_cannot_complete_times_out_and_the_robot_stops():
    class Blocked(CentreTask):
        def act(self, action, motion):
            motion.drive_until(0.5, 0.5, lambda s: False, timeout_s=0.5)

    with open_driver("sim://centre") as driver:
        env = make_env(driver, Blocked)
        env.reset()
        with pytest.raises(DriverTimeout, match="not completed within 0.5 s"):
            env.step(np.zeros(2))
        assert driver.commands[-1][1:] == (0.0, 0.0)


def test_prompt_resetter_asks_once_per_episode_and_refuses_a_closed_input():
    start = Start("orientation 2 (90 deg)", math.pi / 2, landmark="red", landmark_xy=(0.5, 0.25))
    out = io.StringIO()
    PromptResetter(io.StringIO("\n"), out).reset(start, episode=0, seed=0)
    assert out.getvalue().startswith("episode 1: put the robot on the start mark, orientation 2")
    assert "red landmark at (0.50, 0.25)" in out.getvalue()
    with pytest.raises(ConfigError, match="standard input closed"):
        PromptResetter(io.StringIO(""), io.StringIO()).reset(start, episode=1, seed=0)


def test_a_task_that_senses_colours_needs_a_classifier_that_knows_them():
    with open_driver("sim://colours") as driver:
        sim = driver.simulation
        clf = ColourClassifier.fit(sim.calibration_samples(["green"]))
        task = CentreTask(CentreConfig(colour="red"), sim.camera.size, 0.5)
        with pytest.raises(ConfigError, match="classifier knows only green"):
            RobotEnv(driver=driver, task=task, clock=sim.clock, resetter=SimResetter(sim),
                     camera=sim.camera, classifier=clf)
        with pytest.raises(ConfigError, match="needs a camera"):
            RobotEnv(driver=driver, task=task, clock=sim.clock, resetter=SimResetter(sim))


@pytest.mark.parametrize("field, value", [
    ("action_time_s", 0.0), ("action_time_s", -1.0), ("action_time_s", float("nan")),
    ("settle_time_s", -0.1), ("settle_time_s", float("inf")),
])
def test_loop_config_ranges(field, value):
    with pytest.raises(ConfigError, match=f"^{field}: expected"):
        LoopConfig(**{field: value})


def test_the_simulator_reports_measured_wheel_speeds_not_the_command():
    with open_driver("sim://centre") as driver:
        sim = driver.simulation
        sim.place((2.0, 2.0, 0.0))
        driver.set_wheels(0.5, 0.5)
        sim.clock.sleep(1.0)
        assert driver.read().wheel_speeds == pytest.approx((0.5, 0.5), abs=0.01)
        driver.set_wheels(-0.4, 0.4)  # spinning on the spot
        sim.clock.sleep(0.5)
        assert driver.read().wheel_speeds == pytest.approx((-0.4, 0.4), abs=0.01)
        # pinned against the east wall, driving into it at full speed
        sim.place((4.0 - 0.08, 2.0, 0.0))
        driver.set_wheels(1.0, 1.0)
        sim.clock.sleep(2.0)
        left, right = driver.read().wheel_speeds
        assert abs(left) < 0.05 and abs(right) < 0.05
