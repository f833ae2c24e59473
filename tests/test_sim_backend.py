"""The simulator: kinematics, walls, clocks, placement and the driver contract."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from drivers import DriverError, open_driver
from robotctl.errors import ConfigError
from sim_backend import clock as clock_module
from sim_backend.clock import SimClock
from sim_backend.robots import THYMIO2
from sim_backend.world import World


def world() -> World:
    return World(THYMIO2, width_m=4.0, height_m=4.0)


# The motors reach a commanded speed within two physics steps (20 ms), so distances and angles
# match the kinematics to within two steps of motion.
STEP_M = 0.20 * 0.02
STEP_RAD = 2 * 0.5 * 0.20 / 0.095 * 0.02


def test_straight_drive_covers_speed_times_time():
    w = world()
    w.place((1.0, 2.0, 0.0))
    w.wheels = (1.0, 1.0)
    w.advance(2.0)
    x, y, heading = w.pose
    assert x == pytest.approx(1.0 + 2 * 0.20, abs=STEP_M)
    assert y == pytest.approx(2.0, abs=1e-6)
    assert heading == pytest.approx(0.0, abs=1e-9)
    assert w.time_s == pytest.approx(2.0)


def test_spin_turns_at_wheel_speed_over_half_the_wheel_base():
    w = world()
    w.wheels = (-0.5, 0.5)
    w.advance(1.0)
    x, y, heading = w.pose
    assert heading == pytest.approx(2 * 0.5 * 0.20 / 0.095, abs=STEP_RAD)
    assert (x, y) == pytest.approx((2.0, 2.0), abs=1e-6)


def test_walls_stop_the_robot():
    w = world()
    w.place((3.5, 2.0, 0.0))
    w.wheels = (1.0, 1.0)
    w.advance(10.0)
    assert w.pose[0] <= 4.0 - THYMIO2.radius_m + 0.002
    assert w.pose[0] >= 4.0 - THYMIO2.radius_m - 0.03, "the robot should reach the wall"


def test_place_rejects_poses_outside_the_arena():
    with pytest.raises(ValueError, match="outside the arena"):
        world().place((5.0, 1.0, 0.0))


def test_sim_driver_contract_and_command_log():
    with open_driver("sim://centre?seed=3") as d:
        assert d.clock.now() == 0.0
        d.set_wheels(0.5, 0.5)
        d.clock.sleep(1.0)
        s = d.read()
        assert s.wheel_speeds == (0.5, 0.5)
        assert s.odometry is not None and s.time_s == pytest.approx(1.0)
        with pytest.raises(ValueError, match="left wheel speed must be in"):
            d.set_wheels(1.5, 0.0)
    assert d.closed
    assert d.commands[-1][1:] == (0.0, 0.0), "close() must stop the motors"
    with pytest.raises(DriverError, match="closed"):
        d.set_wheels(0.1, 0.1)


@pytest.mark.parametrize("url, match", [
    ("sim://nowhere", "unknown scenario 'nowhere'"),
    ("sim://centre?seed=x", "seed must be an integer"),
    ("sim://centre?sede=1", "unknown option"),
])
def test_sim_urls_are_checked(url, match):
    with pytest.raises(ConfigError, match=match):
        open_driver(url)


@pytest.mark.parametrize("heading", [k * math.pi / 4 for k in range(8)])
def test_place_for_view_puts_the_patch_where_asked(heading):
    with open_driver("sim://centre") as d:
        d.place(d.pose_for_view("red", (0.3, 0.65), heading))
        cam = d.scenario.camera
        u, v = d.camera.renderer.true_centres(d.pose)["red"]
        assert ((u + 0.5) / cam.width, (v + 0.5) / cam.height) == pytest.approx((0.3, 0.65))
        assert d.pose[2] == pytest.approx(heading)


def test_same_seed_same_frames_other_seed_other_noise():
    frames = []
    for seed in (1, 1, 2):
        with open_driver(f"sim://centre?seed={seed}") as d:
            frames.append(d.camera.capture().data.copy())
    assert np.array_equal(frames[0], frames[1])
    assert not np.array_equal(frames[0], frames[2])


def test_time_is_counted_in_whole_physics_steps():
    w = world()
    for _ in range(1000):
        w.advance(0.01)
    assert w.ticks == 1000
    assert w.time_s == 1000 * w.physics_dt_s  # a product, not a float sum that drifts
    assert w.advance(0.004) == 0 and w.ticks == 1000  # World.advance rounds; the clock carries


def test_many_short_sleeps_add_up():
    w = world()
    clock = SimClock(w)
    for _ in range(1000):
        clock.sleep(0.001)  # a tenth of a physics step each
    assert clock.now() == pytest.approx(1.0, abs=1e-9)
    assert w.time_s == pytest.approx(1.0, abs=1e-9)
    for _ in range(300):
        clock.sleep(1 / 30)  # a third of a step over whole steps
    assert clock.now() == pytest.approx(11.0, abs=1e-9)
    assert 0 <= w.time_s - clock.now() < w.physics_dt_s  # the world never lags the clock


@pytest.mark.parametrize("before_s", [0.0, 0.005, 0.013])
def test_a_deadline_loop_on_the_sim_clock_always_ends(before_s):
    w = world()
    clock = SimClock(w)
    clock.sleep(before_s)  # leaves part of a step already simulated
    end = clock.now() + 2.0
    sleeps = 0
    while (remaining := end - clock.now()) > 0:
        clock.sleep(min(0.2, remaining))
        sleeps += 1
        assert sleeps <= 11, f"no progress: {remaining!r} s left at {clock.now()!r}"
    assert clock.now() == pytest.approx(end, abs=1e-9)
    assert 0 <= w.time_s - clock.now() < w.physics_dt_s


def test_sim_clock_ignores_non_positive_sleeps_and_refuses_forever():
    w = world()
    clock = SimClock(w)
    for s in (0.0, -1.0, float("nan")):
        clock.sleep(s)
    assert clock.now() == 0.0 and w.ticks == 0
    with pytest.raises(ValueError, match="finite"):
        clock.sleep(float("inf"))


def test_realtime_deadline_starts_at_the_first_sleep_not_at_creation():
    # whatever happens between making the clock and using it (building the renderer, setting
    # up a run) must not be taken out of the first sleeps: on the old clock these three sleeps
    # took about 0.1 s, the pause having used up the deadline of the first two
    clock = SimClock(world(), realtime=True)
    time.sleep(0.3)
    t0 = time.monotonic()
    for _ in range(3):
        clock.sleep(0.1)
    assert time.monotonic() - t0 >= 0.3 - 0.002  # time.sleep never returns early
    assert clock.now() == pytest.approx(0.3)


def test_a_late_realtime_caller_catches_up_within_a_sliced_hold(monkeypatch):
    # fake wall time: a 0.5 s hold slept as 80 ms slices (a watched view), 0.2 s late to start,
    # ends 0.5 s after its deadline began, as one 0.5 s sleep does; of a 2 s stall 0.5 s is
    # made up (CATCH_UP_S), no more: then the holds wait their whole length again
    wall = [100.0]
    monkeypatch.setattr(clock_module.time, "monotonic", lambda: wall[0])
    monkeypatch.setattr(clock_module.time, "sleep", lambda s: wall.__setitem__(0, wall[0] + s))
    clock = SimClock(world(), realtime=True)

    def hold() -> None:
        for _ in range(6):
            clock.sleep(0.08)
        clock.sleep(0.02)

    clock.sleep(0.02)  # the first deadline: 100.02
    wall[0] += 0.2
    hold()
    assert wall[0] == pytest.approx(100.52)
    wall[0] += 2.0
    hold()
    assert wall[0] == pytest.approx(102.52)  # 0.42 s of the stall made up by this hold,
    hold()
    assert wall[0] == pytest.approx(102.94)  # 0.08 s by the next: 0.5 s in all
    hold()
    assert wall[0] == pytest.approx(103.44)  # and no more


def test_realtime_clock_waits_wall_time_after_a_pause_since_opening():
    with open_driver("sim://centre", realtime=True) as d:
        time.sleep(0.2)  # the caller's own setup after opening the link
        t0 = time.monotonic()
        for _ in range(3):
            d.clock.sleep(0.1)
        assert time.monotonic() - t0 >= 0.3 - 0.002
        assert d.clock.now() == pytest.approx(0.3)


def test_realtime_clock_waits_wall_time():
    with open_driver("sim://centre", realtime=True) as d:
        t0 = time.monotonic()
        for _ in range(3):
            d.clock.sleep(0.1)
        assert time.monotonic() - t0 >= 0.29
        assert d.clock.now() == pytest.approx(0.3)


def test_lockstep_clock_runs_faster_than_wall_time():
    with open_driver("sim://centre") as d:
        t0 = time.monotonic()
        d.clock.sleep(60.0)
        assert d.clock.now() == pytest.approx(60.0)
        assert time.monotonic() - t0 < 30.0
