"""The simulated Thymio II's IR sensors against Enki's, the public model behind asebaplayground
(a recorded table, Debian's python3-enki2 live, and the playground's Thymio through the real
thymio+dbus link): its seven prox.horizontal and two prox.ground.delta readings as that driver
reports them, in the Khepera's IR arenas at the Thymio's scale (sim://obstacle?robot=thymio)."""

from __future__ import annotations

import json
import math
import subprocess
import time
from pathlib import Path

import pytest

from drivers import open_driver
from robotctl.errors import ConfigError
from sim_backend.robots import THYMIO2_IR
from sim_backend.scenarios import SCENARIOS, THYMIO_SCALE, VARIANTS
from sim_backend.thymio_ir import ThymioIR
from sim_backend.world import World
from tests.aseba_stack import running_stack
from tests.components import missing

SYSTEM_PYTHON = "/usr/bin/python3"
PROBE = Path(__file__).with_name("enki_probe.py")
FRONT_M, BACK_M = 0.08, 0.03  # the hull's front arc about the axle, and its flat back
TOLERANCE = 15.0  # units, or 1 % of Enki's reading if larger: Enki's noise is 2.87 units
TOLERANCE_FRACTION = 0.01

# Enki's Thymio2 readings (prox.horizontal[0..6]) at d cm from a straight wall (its front arc d cm
# from the wall, heading 0 or 45 deg to the wall's normal, CCW so the right side faces it), with
# the flat back d cm from a wall ("back"), and with a 3 cm-radius cylinder d cm ahead: each the
# mean of 20 readings of a robot standing still, rounded. Recorded on Debian bookworm with
# python3-enki2 and libenki2 1:1.6.99-2+b6 by:  /usr/bin/python3 tests/enki_probe.py
ENKI_TABLE = [
    ("wall", 0.5, 0, [3894, 4435, 4490, 4436, 3893, 1, 1]),
    ("wall", 1, 0, [3666, 4350, 4441, 4351, 3665, 1, 1]),
    ("wall", 2, 0, [3203, 4094, 4266, 4095, 3204, 1, 1]),
    ("wall", 4, 0, [2402, 3406, 3689, 3406, 2402, 1, 1]),
    ("wall", 6, 0, [1806, 2703, 3010, 2704, 1808, 1, 1]),
    ("wall", 8, 0, [476, 2114, 2394, 2113, 475, 1, 1]),
    ("wall", 10, 0, [1361, 1659, 1898, 1659, 1361, 1, 1]),
    ("wall", 12, 0, [1, 240, 1514, 239, 2, 1, 1]),
    ("wall", 0.5, 45, [2, 1062, 3446, 4356, 4479, 2, 2]),
    ("wall", 1, 45, [1, 1027, 3192, 4235, 4422, 1, 1]),
    ("wall", 2, 45, [1, 1883, 2730, 3921, 4231, 1, 1]),
    ("wall", 4, 45, [1, 1331, 2010, 3175, 3637, 1, 1]),
    ("wall", 6, 45, [1, 1, 575, 2481, 2956, 1, 1]),
    ("wall", 8, 45, [2, 1, 1523, 1927, 2347, 1, 1]),
    ("wall", 10, 45, [1, 1, 2, 309, 1857, 1, 1]),
    ("wall", 12, 45, [1, 2, 1, 1350, 1481, 1, 1]),
    ("back", 0.5, 0, [1, 1, 1, 1, 1, 4488, 4488]),
    ("back", 1, 0, [1, 1, 1, 2, 1, 4441, 4441]),
    ("back", 2, 0, [1, 1, 1, 1, 1, 4266, 4266]),
    ("back", 4, 0, [0, 1, 1, 1, 1, 3687, 3689]),
    ("back", 8, 0, [1, 1, 1, 1, 1, 2395, 2394]),
    ("cylinder", 1, 0, [2, 3826, 4438, 3827, 1, 1, 1]),
    ("cylinder", 2, 0, [1, 2, 4241, 2, 1, 1, 2]),
    ("cylinder", 4, 0, [1, 1, 3529, 2, 2, 2, 1]),
    ("cylinder", 8, 0, [2, 1, 1681, 1, 1, 2, 1]),
]
WHITE_FLOOR = 938.0  # prox.ground.delta on white: Enki's current ground model, the playground's
PLAYGROUND_SIZE_CM = 110.4  # tests/aseba_stack.py's square arena


def simulated(kind: str, d_cm: float, angle_deg: float, seed: int) -> tuple[float, ...]:
    """The simulated Thymio's prox.horizontal where the probe puts Enki's (a 2 m x 2 m arena
    whose border walls are 5 mm half-thick: their surface is the probe's wall)."""
    size, half, d = 2.0, 0.005, d_cm / 100
    circles = ()
    if kind == "wall":
        pose = (size - half - FRONT_M - d, 1.0, math.radians(angle_deg))
    elif kind == "back":
        pose = (half + BACK_M + d, 1.0, 0.0)
    else:
        pose, circles = (1.0, 1.0, 0.0), (((1.0 + FRONT_M + d + 0.03, 1.0), 0.03),)
    world = World(THYMIO2_IR, width_m=size, height_m=size, wall_radius_m=half, circles=circles)
    world.place(pose)
    return ThymioIR(world, seed=seed).read()


def check_against(enki: list[int], sim: tuple[float, ...], where: str) -> None:
    assert len(sim) == 7
    for i, (e, s) in enumerate(zip(enki, sim, strict=True)):
        allowed = max(TOLERANCE, TOLERANCE_FRACTION * e)
        assert abs(s - e) <= allowed, (f"{where}: prox.horizontal[{i}] reads {s:g}, Enki {e} "
                                       f"(tolerance {allowed:g})")


@pytest.mark.parametrize(("kind", "d_cm", "angle_deg", "enki"), ENKI_TABLE)
def test_readings_match_enkis_at_the_same_distances(kind, d_cm, angle_deg, enki):
    for seed in (0, 1):
        check_against(enki, simulated(kind, d_cm, angle_deg, seed),
                      f"{kind} {d_cm} cm at {angle_deg} deg, seed {seed}")


def test_response_falls_from_full_scale_at_contact_to_nothing_beyond_14_cm():
    front = [simulated("wall", d, 0, seed=0)[2] for d in (0.0, 1, 2, 4, 8, 12, 13.5, 14.5, 20)]
    assert front[0] >= 4490, "at contact: near Enki's full scale 4505"
    assert all(a > b for a, b in zip(front[:7], front[1:7], strict=False)), front
    assert front[6] > 1100, "13.5 cm from the front sensor (8 mm behind the hull): still seen"
    assert max(front[7:]) <= 15, "beyond the 14 cm range only noise is left"


@pytest.mark.x86_ci  # Enki's numbers do not depend on the architecture; its package is x86 CI's
def test_enki_live_gives_the_recorded_table_and_the_simulator_matches_it():
    try:
        found = subprocess.run([SYSTEM_PYTHON, "-c", "import pyenki"], capture_output=True,
                               timeout=60).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        found = False
    if not found:
        missing(f"{SYSTEM_PYTHON} cannot import pyenki; install with: "
                "apt-get install -y python3-enki2")
    out = subprocess.run([SYSTEM_PYTHON, str(PROBE)], capture_output=True, text=True,
                         timeout=120, check=True).stdout
    live = [(k, d, a, r) for k, d, a, r in json.loads(out)]
    assert [row[:3] for row in live] == [row[:3] for row in ENKI_TABLE]
    for (kind, d_cm, angle_deg, readings), (_, _, _, recorded) in zip(live, ENKI_TABLE,
                                                                     strict=True):
        where = f"{kind} {d_cm} cm at {angle_deg} deg"
        assert all(abs(a - b) <= 5 for a, b in zip(readings, recorded, strict=True)), (
            f"{where}: Enki now reads {readings}, the table says {recorded}")
        check_against(readings, simulated(kind, d_cm, angle_deg, seed=0), where)


@pytest.mark.parametrize(("d_cm", "angle_deg"), [(2, 0), (8, 0), (4, 45)])
def test_asebaplayground_thymio_through_the_real_link_reads_as_the_simulated_one(
    tmp_path: Path, d_cm: float, angle_deg: float
):
    x_cm = PLAYGROUND_SIZE_CM - FRONT_M * 100 - d_cm  # the front arc d_cm from the east wall
    with running_stack(tmp_path, x=x_cm, y=PLAYGROUND_SIZE_CM / 2,
                       angle=math.radians(angle_deg)) as stack, open_driver(stack.url()) as robot:
        deadline = time.monotonic() + 20.0  # the on-robot program fills its array at 10 Hz
        while max(robot.read().proximity) == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.2)
        real = robot.read()
    where = f"playground, wall {d_cm} cm at {angle_deg} deg"
    check_against([round(v) for v in real.proximity],
                  simulated("wall", d_cm, angle_deg, seed=0), where)
    assert len(real.ground) == 2
    assert abs(sum(real.ground) / 2 - WHITE_FLOOR) < 40, f"{where}: ground {real.ground}"


def test_thymio_in_an_ir_arena_reads_like_the_thymio_dbus_driver():
    with open_driver("sim://obstacle?robot=thymio&seed=4") as d:
        s = d.read()
        assert len(s.proximity) == 7 and len(s.ground) == 2
        assert all(v == int(v) and 0 <= v <= 4505 for v in (*s.proximity, *s.ground))
        assert max(s.proximity) < 50, "nothing within 14 cm of the start: noise only"
        assert all(abs(g - WHITE_FLOOR) < 50 for g in s.ground)
        assert s.odometry is None and s.acceleration == () and s.ambient == ()
        assert d.world.robot is THYMIO2_IR
        with pytest.raises(ConfigError, match="no camera"):
            _ = d.camera


def test_a_thymio_driving_at_a_wall_sees_it_grow_then_stops_against_it():
    with open_driver("sim://constrained?robot=thymio&seed=2") as d:
        x0 = 0.6 - 0.01 - FRONT_M - 0.10  # the front 10 cm from the east wall's surface
        d.place((x0, 0.3, 0.0), seed=2)
        far = d.read().proximity[2]
        check_against(ENKI_TABLE[6][3], d.read().proximity, "10 cm through the driver")
        d.set_wheels(0.25, 0.25)  # 5 cm/s
        d.clock.sleep(1.0)
        near = d.read().proximity[2]
        d.clock.sleep(2.0)
        pressed = d.read()
        assert far < near < pressed.proximity[2], (far, near, pressed.proximity)
        assert d.collisions == 1
        assert d.pose[0] == pytest.approx(0.6 - 0.01 - FRONT_M, abs=0.002)
        assert max(abs(w) for w in pressed.wheel_speeds) < 0.05, "pinned: the wheels slip"


def test_the_thymio_turns_about_its_axle():
    with open_driver("sim://obstacle?robot=thymio") as d:
        x, y, _ = d.pose
        d.set_wheels(-0.5, 0.5)
        d.clock.sleep(1.0)
        px, py, heading = d.pose
        assert math.hypot(px - x, py - y) < 1e-3
        # 0.1 m/s each way on wheels 93.5 mm apart: 2.14 rad/s
        assert heading == pytest.approx(0.2 / 0.0935, rel=0.03)


def test_noise_comes_from_the_seed():
    def readings(url: str, reseed: int | None = None) -> list[tuple[float, ...]]:
        with open_driver(url) as d:
            d.place((0.6 - 0.01 - FRONT_M - 0.04, 0.3, 0.0), seed=reseed)
            return [d.read().proximity + d.read().ground for _ in range(5)]

    a = readings("sim://constrained?robot=thymio&seed=7")
    assert a == readings("sim://constrained?robot=thymio&seed=7")
    assert a != readings("sim://constrained?robot=thymio&seed=8")
    assert readings("sim://constrained?robot=thymio&seed=1", reseed=9) == readings(
        "sim://constrained?robot=thymio&seed=2", reseed=9)
    assert len({r[2] for r in a}) > 1, "the noise varies from reading to reading"


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_each_thymio_arena_is_its_khepera_arena_at_twice_the_size_with_free_starts(name):
    khepera, thymio = SCENARIOS[name], VARIANTS[name]["thymio"]
    assert thymio.width_m == pytest.approx(THYMIO_SCALE * khepera.width_m)
    assert len(thymio.circles) == len(khepera.circles)
    assert len(thymio.starts) == len(khepera.starts)
    with open_driver(f"sim://{name}?robot=thymio") as d:
        for pose in (thymio.start, *thymio.starts):
            d.place(pose)
            d.clock.sleep(0.2)
            assert d.collisions == 0, f"{name}: the Thymio starts touching something at {pose}"
            assert max(d.read().proximity) < 4400, f"{name}: pressed against a wall at {pose}"


def test_the_default_robot_stays_the_khepera_and_unknown_robots_are_refused():
    with open_driver("sim://obstacle") as d:
        assert len(d.read().proximity) == 8
    with pytest.raises(ConfigError, match=r"robot 'epuck': the obstacle scenario simulates a "
                                          r"khepera or a thymio"):
        open_driver("sim://obstacle?robot=epuck")
    with pytest.raises(ConfigError, match=r"robot 'khepera': the centre scenario simulates a "
                                          r"thymio$"):
        open_driver("sim://centre?robot=khepera")


def test_every_round_obstacle_of_the_thymio_arenas_is_seen_from_every_front_bearing():
    """Enki's three rays miss thin posts (a 16 mm pin reads 0 from most bearings): each post must
    read over 80 units (28 noise sd) from bearings within 50 deg of ahead, 5 to 60 mm away."""
    posts = {r for v in VARIANTS.values() for _, r in v["thymio"].circles}
    assert min(posts) >= 0.035
    for radius in sorted(posts):
        world = World(THYMIO2_IR, width_m=2.0, height_m=2.0, circles=(((1.0, 1.0), radius),))
        ir = ThymioIR(world)
        for gap_mm in (5, 10, 20, 30, 40, 50, 60):
            for bearing_deg in range(-50, 51):
                b, reach = math.radians(bearing_deg), FRONT_M + gap_mm / 1000 + radius
                world.place((1.0 - reach * math.cos(b), 1.0 - reach * math.sin(b), 0.0))
                seen = max(ir.noiseless())
                assert seen > 80, (f"a {radius * 1000:g} mm post {gap_mm} mm away at "
                                   f"{bearing_deg} deg reads {seen:.0f}")


@pytest.mark.parametrize(("heading", "extent_m"), [(0.0, FRONT_M), (math.pi, BACK_M),
                                                    (math.pi / 2, 0.055), (-math.pi / 2, 0.055)])
def test_the_body_reaches_80_mm_ahead_30_behind_and_55_to_each_side_of_the_axle(heading,
                                                                                 extent_m):
    """Enki's hull, 110 mm x 110 mm about the axle (the east wall's surface: 1.995 m)."""
    for gap_m, touching in ((0.001, 0), (-0.001, 1)):
        world = World(THYMIO2_IR, width_m=2.0, height_m=2.0, wall_radius_m=0.005)
        world.place((2.0 - 0.005 - extent_m - gap_m, 1.0, heading))
        world.step(2)
        assert world.collisions == touching, (heading, gap_m)
