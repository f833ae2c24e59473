"""The simulated Khepera: IR ring, collisions, encoders, arenas, and the obstacle / wall tasks
on it through build() (no camera)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from drivers import DriverError, Sensors, open_driver
from robotctl.errors import ConfigError
from robotctl.experiments.khepera import WALL_ACCEPTANCE, Contacts, acceptable, touching
from robotctl.experiments.khepera_rules import right_wall_follower
from robotctl.reward.expression import EstimatorSpec, RewardConfig
from robotctl.runs.build import build, build_env, stored_config
from robotctl.runs.config import RunConfig, RunSpec
from robotctl.runs.store import RunStore
from robotctl.tasks import ObstacleConfig, ObstacleTask, WallConfig, WallTask
from robotctl.tasks.obstacle import INTEGRAL_RF, MAXIMUM_RF
from robotctl.tasks.wall import WALL_RF
from sim_backend.scenarios import SCENARIOS
from sim_backend.sensors import KHEPERA_ANGLES_DEG


def test_khepera_reads_eight_ir_values_in_10_bit_units_and_has_no_camera():
    with open_driver("sim://obstacle?robot=khepera&seed=1") as d:
        s = d.read()
        assert len(s.proximity) == 8 and s.ambient == ()
        assert all(0 <= v <= 1023 and v == int(v) for v in s.proximity)
        assert max(s.proximity) < 80, "nothing within 50 mm of the start: baseline and noise"
        with pytest.raises(ConfigError, match="no camera"):
            _ = d.camera
    assert d.commands[-1][1:] == (0.0, 0.0), "close() must stop the motors"


def test_robot_option_must_match_the_scenario_or_one_of_its_variants():
    with pytest.raises(ConfigError, match="robot 'khepera': the corridor scenario simulates a "
                                          "thymio"):
        open_driver("sim://corridor?robot=khepera")
    open_driver("sim://centre?robot=thymio").close()
    with open_driver("sim://obstacle?robot=thymio") as d:  # tests/test_sim_thymio_ir.py
        assert len(d.read().proximity) == 7


@pytest.mark.parametrize("bearing, sensors", [
    (0.0, (2, 3)), (-math.pi / 2, (5,)), (math.pi / 2, (0,)), (math.pi, (6, 7)),
])
def test_the_sensor_facing_an_obstacle_reads_high(bearing, sensors):
    # the obstacle at (0.2, 0.2), radius 30 mm, 10 mm from the body's edge at ``bearing`` from
    # the robot's heading (0.3 rad)
    with open_driver("sim://obstacle?seed=0") as d:
        r, heading = 0.03 + 0.0275 + 0.01, 0.3
        x = 0.2 - r * math.cos(heading + bearing)
        y = 0.2 - r * math.sin(heading + bearing)
        d.place((x, y, heading))
        p = np.array(d.read().proximity)
        assert p[list(sensors)].min() > 500
        facing = math.degrees(bearing)
        away = [i for i, a in enumerate(KHEPERA_ANGLES_DEG)
                if abs(math.remainder(a - facing, 360.0)) > 90]
        assert p[away].max() < 200, "sensors turned away from it read nothing"


@pytest.mark.parametrize("gap_m", [0.005, 0.010, 0.016])
def test_a_pin_between_two_sensors_near_the_body_is_seen(gap_m):
    # the constrained arena's 8 mm pin at (0.2, 0.1), 65 deg right of the heading: between the
    # right (-90) and front-right (-45) sensors, where 60 deg cones saw nothing
    with open_driver("sim://constrained?seed=0") as d:
        r, heading, bearing = 0.004 + 0.0275 + gap_m, math.pi / 2, math.radians(-65)
        d.place((0.2 - r * math.cos(heading + bearing), 0.1 - r * math.sin(heading + bearing),
                 heading))
        p = d.read().proximity
        assert min(p[4], p[5]) > 300
        assert max(p[:4]) < 80


def test_bumps_are_counted_and_free_driving_is_not():
    with open_driver("sim://obstacle?seed=0") as d:
        d.place((0.4, 0.45, 0.0))
        d.set_wheels(0.5, 0.5)
        d.clock.sleep(1.0)
        assert d.collisions == 0
        d.place((0.2, 0.12, math.pi / 2))  # 80 mm south of the obstacle's centre, facing it
        d.clock.sleep(2.0)
        assert d.collisions == 1
        assert d.pose[1] < 0.2 - 0.03 - 0.0275 + 0.002, "the obstacle stops the robot"


def test_odometry_comes_from_the_encoders():
    with open_driver("sim://obstacle?seed=0") as d:
        d.place((0.4, 0.45, 0.0))
        d.set_wheels(0.5, 0.3)
        d.clock.sleep(1.5)
        d.stop()
        d.clock.sleep(0.1)
        x, y, heading = d.read().odometry
        tx, ty, th = d.pose
        assert (x, y) == pytest.approx((tx, ty), abs=0.001) and heading == pytest.approx(th,
                                                                                         abs=0.02)
        assert (x, y) != (0.4, 0.45)


@pytest.mark.parametrize("name", ["obstacle", "constrained", "wall", "circle"])
def test_free_poses_and_start_marks_are_free(name):
    with open_driver(f"sim://{name}") as d:
        w = d.world
        for u in (0.1, 0.5, 0.9):
            x, y, _ = d.free_pose((u, u), 0.0)
            assert w.is_free(x, y, 0.0099)
        for k in range(len(SCENARIOS[name].starts)):
            x, y, _ = d.scenario_pose(k)
            assert w.is_free(x, y, 0.005)
    assert all(r == 0.004 for _, r in SCENARIOS["constrained"].circles)


def test_the_circle_is_a_round_wall_the_robot_starts_beside_on_its_right():
    walls = np.array(SCENARIOS["circle"].walls).reshape(-1, 2)
    assert np.hypot(*(walls - 0.3).T) == pytest.approx(0.25), "every corner on the circle"
    with open_driver("sim://circle?seed=0") as d:
        for k in range(4):
            d.place(d.scenario_pose(k), seed=k)
            x, y, _ = d.pose
            assert math.hypot(x - 0.3, y - 0.3) == pytest.approx(0.25 - 0.005 - 0.0275 - 0.015)
            ir = np.array(d.read().proximity) / 1023
            assert ir[5] > 0.2 and ir[4] > 0.05, "the wall 15 mm off the right side"
            assert max(ir[:3]) < 0.05, "nothing on the left or ahead"


def test_a_hand_written_follower_is_acceptable_by_the_circular_wall():
    config = RunConfig(run=RunSpec(task="wall", driver="sim://circle?seed=3", seed=3))
    with build_env(config) as env:
        s, _ = env.reset(options={"evaluation": True})
        s6, ds6 = [], []
        for _ in range(150):
            s, *_, info = env.step(np.array([right_wall_follower(s)]))
            s6.append(info["right"])
            ds6.append(info["dright"])
        bumps = env.driver.simulation.collisions
    assert acceptable(bumps, s6, ds6), (bumps, min(s6), np.mean(ds6))
    assert not acceptable(bumps, [*s6, 0.02], ds6), "losing the wall once is not"
    assert not acceptable(1, s6, ds6), "nor one contact"


def test_one_fixed_acceptance_rule_judges_every_wall_run():
    """Not the run's own final theta+: a wandering 0.04 mean |d s6| fails whatever theta+ a
    run ended with, a steady 0.02 passes even where Dynamic-UPA drove theta+ to 0.002."""
    s6 = [0.3] * 400
    assert not acceptable(0, s6, [0.04] * 400)
    assert acceptable(0, s6, [0.02] * 400)
    assert acceptable(0, [0.05] * 400, [0.029] * 400), "s6 may touch 0.05"
    assert WALL_ACCEPTANCE["test_moves"] == 400 and WALL_ACCEPTANCE["arena"] == "circle"
    assert json.loads(json.dumps(WALL_ACCEPTANCE)) == WALL_ACCEPTANCE, "written into the JSON"


def reading(values):
    return Sensors(time_s=0.0, proximity=tuple(values))


def test_obstacle_task_normalises_ir_and_rewards_by_its_rf():
    t = ObstacleTask(ObstacleConfig(reward=INTEGRAL_RF))
    t.reset()
    far = t.observe({}, reading([0] * 8))
    assert far.state.shape == (8,) and far.reward == 1.0  # d(rho) = 0 < 0.2 (first step)
    near = t.observe({}, reading([1023] * 6 + [0, 0]))
    assert near.state == pytest.approx([1] * 6 + [0, 0])
    assert near.metrics["rho"] == pytest.approx(6.0) and near.metrics["drho"] == pytest.approx(6)
    assert near.reward == -1.0  # rho 6 > 1.8 and d(rho) 6 >= 0.2
    receding = t.observe({}, reading([600] * 6 + [0, 0]))
    assert receding.reward == 1.0  # rho still > 1.8 but d(rho) < 0.2: the reward has priority
    with pytest.raises(DriverError, match="needs 8 IR proximity readings, the robot gave 7"):
        t.observe({}, reading([0] * 7))


@pytest.mark.parametrize("spec, match", [
    (EstimatorSpec("light"), "obstacle.reward.estimators.g.sensor: expected 'ir'"),
    (EstimatorSpec("ir", index=(8,)), "obstacle.reward.estimators.g.index: expected indices 0..7"),
    (EstimatorSpec("ir", weights=(1, 2)), "obstacle.reward.estimators.g.weights: expected 8"),
])
def test_an_rf_the_ir_ring_cannot_feed_is_refused_before_the_robot_moves(spec, match):
    rf = RewardConfig(negative="g > 1", estimators={"g": spec})
    with pytest.raises(ConfigError, match=match):
        ObstacleTask(ObstacleConfig(reward=rf))


def odometry_reading(values, xy):
    return Sensors(time_s=0.0, proximity=tuple(values), odometry=(*xy, 0.0))


def test_the_default_rfs_penalise_contact_the_robot_can_tell():
    t = ObstacleTask(ObstacleConfig())
    t.reset()
    assert t.observe({}, odometry_reading([0] * 8, (0.0, 0.0))).reward == 1.0
    free = t.observe({}, odometry_reading([0] * 8, (0.0195, 0.0)))
    assert (free.reward, free.metrics["contact"]) == (1.0, 0.0), "19.5 of 20 mm: free"
    stalled = t.observe({}, odometry_reading([0] * 8, (0.0305, 0.0)))
    assert (stalled.reward, stalled.metrics["contact"]) == (-1.0, 1.0), "11 of 20 mm: blocked"
    saturated = t.observe({}, odometry_reading([0, 0, 1003, 1003, 0, 0, 0, 0], (0.0505, 0.0)))
    assert saturated.reward == -1.0
    pressed = t.observe({}, odometry_reading([0, 0, 1003, 1003, 0, 0, 0, 0], (0.0505, 0.0)))
    assert pressed.metrics["dnear"] == 0.0 and pressed.reward == -1.0, "the seed's tie: penalty"
    w = WallTask(WallConfig())
    w.reset()
    assert w.observe({}, reading([0] * 5 + [500, 0, 0])).reward == 1.0
    assert w.observe({}, reading([0] * 5 + [700, 0, 0])).reward == -1.0, "pressed: s6 > 0.65"
    assert w.observe({}, reading([0] * 5 + [700, 0, 0])).reward == -1.0, "steady, still pressed"
    assert w.observe({}, reading([0] * 5 + [400, 0, 0])).reward == 1.0, "|d s6| 0.29 < 0.3"
    assert w.observe({}, reading([0] * 3 + [1010, 0, 500, 0, 0])).reward == -1.0, "contact"


def test_wall_task_rf_watches_the_right_sensor():
    t = WallTask(WallConfig(reward=WALL_RF))
    t.reset()
    assert t.observe({}, reading([0] * 5 + [500, 0, 0])).reward == 1.0
    assert t.observe({}, reading([0] * 5 + [520, 0, 0])).reward == 1.0   # |d s6| 0.02 < 0.05
    assert t.observe({}, reading([0] * 5 + [900, 0, 0])).reward == 0.0
    assert t.observe({}, reading([0] * 8)).reward == -1.0                 # s6 0 < 0.1
    assert t.observe({}, reading([0] * 8)).reward == -1.0, "no change, but no wall: penalty wins"


class Recorder:
    def __init__(self):
        self.calls = []

    def drive(self, left, right, seconds):
        self.calls.append((left, right, seconds))


def test_the_action_turns_on_the_spot_then_moves_forward():
    m = Recorder()
    ObstacleTask(ObstacleConfig()).act(np.array([0.5]), m)
    (l1, r1, t1), (l2, r2, t2) = m.calls
    assert (l1, r1) == (-0.5, 0.5) and (l2, r2) == (0.5, 0.5)
    assert t1 == pytest.approx(math.pi / 4 * 0.053 / 2 / 0.04)  # 45 deg at 0.04 m/s wheels
    assert t2 == pytest.approx(0.02 / 0.04)
    m = Recorder()
    ObstacleTask(ObstacleConfig()).act(np.array([0.0]), m)
    assert len(m.calls) == 1


def test_obstacle_runs_through_build_without_a_camera_and_stores_its_rf(tmp_path):
    config = RunConfig(run=RunSpec(task="obstacle", learner="random", episodes=1,
                                   eval_episodes=0),
                       obstacle=ObstacleConfig(steps_per_episode=5, reward=INTEGRAL_RF))
    with build(config, out=tmp_path / "run") as r:
        assert r.env.camera is None and r.env.classifier is None
        summary = r.execute()
    assert summary["episodes"][0]["steps"] == 5
    with RunStore.open(tmp_path / "run" / "run.db") as store:
        stored = store.run_info()["config"]["obstacle"]["reward"]
    assert stored["positive"] == "drho < theta_plus"
    assert stored["parameters"] == {"theta_plus": 0.2, "theta_minus": 1.8}
    assert stored_config(tmp_path / "run") == config, "the RF reads back for --resume"


def test_a_placement_replays_exactly_whatever_the_sleeps_before_it():
    with open_driver("sim://wall?seed=0") as d:
        seen = []
        for _ in range(2):
            d.place(d.scenario_pose(0), seed=5)
            d.set_wheels(-0.5, 0.5)
            d.clock.sleep(0.3)
            d.set_wheels(0.5, 0.5)
            d.clock.sleep(0.375)  # 37.5 physics steps: the next sleep starts mid-step
            d.stop()
            seen.append((d.pose, d.read().proximity))
        assert seen[0] == seen[1]


@pytest.mark.parametrize("rf, rewarded", [(None, False), (MAXIMUM_RF, True)])
def test_a_move_into_contact_is_penalised_never_rewarded(rf, rewarded):
    """Straight on into the constrained arena's walls: the default RF penalises every move that
    ends touching (or bumped), the seed's maximum RF rewards some of them (the tie it loses)."""
    task = ObstacleConfig() if rf is None else ObstacleConfig(reward=rf)
    config = RunConfig(run=RunSpec(task="obstacle", driver="sim://constrained?seed=0", seed=0),
                       obstacle=task)
    rewards = []
    with build_env(config) as env:
        sim = env.driver.simulation
        for _ in range(4):
            env.reset(options={"evaluation": True})
            for _ in range(40):
                bumps = sim.collisions
                _, r, *_ = env.step(np.array([0.0]))
                if sim.collisions > bumps or touching(sim):
                    rewards.append(r)
    assert len(rewards) >= 20, "the robot did reach the walls"
    assert (1.0 in rewards) is rewarded, rewards
    if not rewarded:
        assert set(rewards) == {-1.0}


def test_a_robot_trapped_turning_in_a_corner_is_one_contact_not_one_per_move():
    """Turning 90 deg left and right in turn, pressed into the constrained arena's walls: the
    simulator counts a bump at almost every move; the experiments count contacts begun."""
    config = RunConfig(run=RunSpec(task="obstacle", driver="sim://constrained?seed=0", seed=0))
    with build_env(config) as env:
        env.reset(options={"evaluation": True})
        sim = env.driver.simulation
        contacts, bumps = Contacts(), sim.collisions
        contacts.watch(sim)
        for k in range(100):
            env.step(np.array([1.0 if k % 2 else -1.0]))
            contacts.move(first=k == 0)
        bumps = sim.collisions - bumps
    assert bumps >= 20, "the simulator's count: a bump per move or so"
    assert contacts.begun <= 3 and contacts.moves_in_contact >= 50, contacts
    assert contacts.moves == 100 and 0.1 < contacts.distance_m < 2.0
