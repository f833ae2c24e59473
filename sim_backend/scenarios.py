"""Named simulated set-ups: the arena, its walls and obstacles, and the camera, range finder or
IR sensors for each task.

Thymio scenarios (``centre``, ``colours``) have a ceiling and an upward camera; the corridor
scenarios (``corridor``, ``corridor-obstacles``) a Thymio with a laser range finder in an office
course of walls; Khepera scenarios (``obstacle``, ``constrained``, ``wall``, ``circle``) have IR
proximity sensors and no camera:

* ``obstacle``: a 0.8 m x 0.8 m open arena with six round obstacles (25-40 mm) and a block;
* ``constrained``: the seed's test arena (its fig. 5.10): a 0.3 m x 0.3 m square, a seventh of
  ``obstacle``'s free surface, with two 8 mm pins 0.1 m from two sides and 0.14 m apart, so
  the robot (55 mm) passes between them and between a pin and the wall;
* ``wall``: a wall-following course, a 0.9 m x 0.6 m room whose walls have two bays and a
  corner block to follow around (starts by the wall, which is on the robot's right);
* ``circle``: the seed's wall-following test arena of fig. 5.14 (left), a round room 0.5 m
  across (a 48-sided polygon, sides of 33 mm, within 0.5 mm of the circle) in a 0.6 m square:
  the robot 15 mm from the wall turns about 4 deg per 15 mm move to follow it (starts by the
  wall, on the robot's right: counter-clockwise).

Each Khepera arena also has a Thymio II variant (:data:`VARIANTS`, ``sim://obstacle?robot=thymio``):
the same arena at the Thymio's scale, every length doubled (the Thymio's 110 mm body is twice the
Khepera's 55 mm: it passes between the pins as the Khepera does, and starts 30 mm from the wall),
with its seven proximity and two ground sensors (:mod:`sim_backend.thymio_ir`). Round obstacles
are at least :data:`THYMIO_MIN_POST_M` (35 mm) in radius: Enki's three-ray sensors do not see
``constrained``'s pins at twice their size (16 mm across) from most bearings even 10 mm away,
and a 35 mm post is the thinnest they see (over 80 units) from every bearing within 50 deg of
straight ahead up to 60 mm from the body. ``constrained``'s posts leave 210 mm between them
and 155 mm to the walls for the 110 mm Thymio.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from sim_backend.camera import CeilingPatch, PinholeCamera
from sim_backend.corridor import CORRIDOR_START, corridor_walls
from sim_backend.rangefinder import RangeFinder
from sim_backend.robots import KHEPERA2, THYMIO2, THYMIO2_IR, RobotSpec
from sim_backend.sensors import IRSpec
from sim_backend.thymio_ir import ThymioIRSpec
from sim_backend.world import Circle, Wall


@dataclass(frozen=True)
class Scenario:
    """Everything a simulated run needs besides its seed.

    Attributes:
        robot: the simulated robot.
        width_m, height_m: arena size, m (walls on the border).
        patches: coloured discs on the ceiling.
        camera: the upward camera (its ``ceiling_height_m`` is the ceiling above the lens).
        start: the robot's pose when the world is built, (x m, y m, heading rad).
        walls: static walls inside the arena (the corridor course; the wall course's bays).
        range_finder: the robot's laser scanner, or None (no ``range_scan`` in readings).
        circles: round obstacles inside the arena.
        wall_radius_m: half the thickness of the border and walls, m.
        ir: the robot's IR sensors (the Khepera's ring or the Thymio's), or None (none
            simulated: the camera and corridor scenarios).
        starts: poses episodes may start from (used by tasks that start by a wall); empty:
            anywhere free.
    """

    robot: RobotSpec
    width_m: float
    height_m: float
    patches: tuple[CeilingPatch, ...]
    camera: PinholeCamera | None = field(default_factory=PinholeCamera)
    start: tuple[float, float, float] = (2.0, 2.0, 0.0)
    walls: tuple[Wall, ...] = ()
    range_finder: RangeFinder | None = None
    circles: tuple[Circle, ...] = ()
    wall_radius_m: float = 0.02
    ir: IRSpec | ThymioIRSpec | None = None
    starts: tuple[tuple[float, float, float], ...] = ()


SCENARIOS: dict[str, Scenario] = {
    # seed 003's experiment: a red patch on the ceiling of a 4 m x 4 m room, 2 m above the camera.
    "centre": Scenario(
        robot=THYMIO2,
        width_m=4.0,
        height_m=4.0,
        patches=(CeilingPatch("red", centre_m=(2.0, 2.0), radius_m=0.10, rgb=(200, 40, 40)),),
        camera=PinholeCamera(ceiling_height_m=2.0),
        start=(2.0, 1.5, 0.0),
    ),
    # five landmarks of distinct hues around the middle of the room's ceiling (vision benchmarks
    # and tests; multi-landmark tasks)
    "colours": Scenario(
        robot=THYMIO2,
        width_m=4.0,
        height_m=4.0,
        patches=(
            CeilingPatch("red", (2.0, 2.0), 0.12, (170, 40, 40)),
            CeilingPatch("green", (2.3, 2.1), 0.12, (40, 150, 60)),
            CeilingPatch("blue", (1.7, 1.9), 0.12, (40, 60, 170)),
            CeilingPatch("yellow", (2.1, 2.4), 0.12, (170, 160, 40)),
            CeilingPatch("magenta", (1.9, 1.6), 0.12, (160, 40, 150)),
        ),
        start=(2.0, 2.0, 0.0),
    ),
    # seeds 001/002's office course at a Thymio's scale: forward, right into a hallway, left
    # into the goal corridor facing East (sim_backend.corridor); "corridor-obstacles" adds the
    # robustness experiment's trashcan and chair
    "corridor": Scenario(
        robot=THYMIO2, width_m=3.0, height_m=4.0, patches=(), start=CORRIDOR_START,
        walls=corridor_walls(obstacles=False), range_finder=RangeFinder(),
    ),
    "corridor-obstacles": Scenario(
        robot=THYMIO2, width_m=3.0, height_m=4.0, patches=(), start=CORRIDOR_START,
        walls=corridor_walls(obstacles=True), range_finder=RangeFinder(),
    ),
}

_PINS = (((0.1, 0.2), 0.004), ((0.2, 0.1), 0.004))
_ROUND_ROOM = ((0.3, 0.3), 0.25)  # the circle scenario's wall: centre (m, m), radius (m)


def _round_room(centre: tuple[float, float], radius_m: float, sides: int = 48
                ) -> tuple[Wall, ...]:
    """A circle's wall as ``sides`` straight walls between points on it."""
    (cx, cy), r = centre, radius_m
    points = [(cx + r * math.cos(2 * math.pi * k / sides),
               cy + r * math.sin(2 * math.pi * k / sides)) for k in range(sides)]
    return tuple(zip(points, points[1:] + points[:1], strict=True))


def _round_room_starts(centre: tuple[float, float], radius_m: float, inset_m: float,
                       marks: int = 4) -> tuple[tuple[float, float, float], ...]:
    """``marks`` poses whose centre is ``inset_m`` inside a round wall's centre line, facing
    along it counter-clockwise (the wall on the robot's right)."""
    (cx, cy), d = centre, radius_m - inset_m
    return tuple((cx + d * math.cos(a), cy + d * math.sin(a), a + math.pi / 2)
                 for a in (2 * math.pi * k / marks for k in range(marks)))


# 15 mm between the body and the wall (5 mm half-thick), as on the wall course
_CIRCLE_STARTS = _round_room_starts(*_ROUND_ROOM, 0.005 + KHEPERA2.radius_m + 0.015)

SCENARIOS.update({
    "obstacle": Scenario(
        robot=KHEPERA2, width_m=0.8, height_m=0.8, patches=(), camera=None,
        start=(0.4, 0.4, 0.0), wall_radius_m=0.005, ir=IRSpec(),
        circles=(((0.2, 0.2), 0.03), ((0.6, 0.25), 0.04), ((0.25, 0.6), 0.025),
                 ((0.55, 0.6), 0.03), ((0.4, 0.15), 0.025), ((0.7, 0.45), 0.025)),
        walls=(((0.1, 0.4), (0.2, 0.4)),),
    ),
    "constrained": Scenario(
        robot=KHEPERA2, width_m=0.3, height_m=0.3, patches=(), camera=None,
        start=(0.15, 0.15, 0.0), wall_radius_m=0.005, ir=IRSpec(), circles=_PINS,
    ),
    "wall": Scenario(
        robot=KHEPERA2, width_m=0.9, height_m=0.6, patches=(), camera=None,
        start=(0.45, 0.57, 0.0), wall_radius_m=0.005, ir=IRSpec(),
        # two bays in the south wall and a block in the north-east corner
        walls=(((0.25, 0.0), (0.25, 0.12)), ((0.25, 0.12), (0.4, 0.12)),
                  ((0.4, 0.12), (0.4, 0.0)), ((0.6, 0.0), (0.6, 0.08)),
                  ((0.6, 0.08), (0.7, 0.08)), ((0.7, 0.08), (0.7, 0.0)),
                  ((0.75, 0.6), (0.75, 0.45)), ((0.75, 0.45), (0.9, 0.45))),
        # 15 mm from a wall, facing along it with the wall on the right (counter-clockwise)
        starts=((0.12, 0.048, 0.0), (0.852, 0.25, math.pi / 2), (0.5, 0.552, math.pi),
                (0.048, 0.35, -math.pi / 2)),
    ),
    "circle": Scenario(
        robot=KHEPERA2, width_m=0.6, height_m=0.6, patches=(), camera=None,
        start=_CIRCLE_STARTS[0], wall_radius_m=0.005, ir=IRSpec(),
        walls=_round_room(*_ROUND_ROOM), starts=_CIRCLE_STARTS,
    ),
})


def _scaled(scenario: Scenario, k: float, robot: RobotSpec, ir: ThymioIRSpec,
            min_post_m: float) -> Scenario:
    """``scenario`` with every length times ``k`` (round obstacles at least ``min_post_m`` in
    radius), for ``robot`` with ``ir``; it starts from its first marked start if it has any (the
    wall course's ``start`` would press the Thymio's corners into the wall)."""
    def point(p: tuple[float, float]) -> tuple[float, float]:
        return (p[0] * k, p[1] * k)

    def pose(p: tuple[float, float, float]) -> tuple[float, float, float]:
        return (p[0] * k, p[1] * k, p[2])

    return replace(
        scenario, robot=robot, ir=ir, width_m=scenario.width_m * k,
        height_m=scenario.height_m * k, start=pose((*scenario.starts, scenario.start)[0]),
        walls=tuple((point(a), point(b)) for a, b in scenario.walls),
        circles=tuple((point(c), max(r * k, min_post_m)) for c, r in scenario.circles),
        wall_radius_m=scenario.wall_radius_m * k, starts=tuple(pose(p) for p in scenario.starts),
    )


THYMIO_SCALE = 2.0
"""The Thymio variants' lengths over the Khepera arenas' (110 mm over 55 mm bodies)."""
THYMIO_MIN_POST_M = 0.035
"""The Thymio variants' thinnest round obstacle, radius in m (see the module docstring)."""
VARIANTS: dict[str, dict[str, Scenario]] = {
    name: {"thymio": _scaled(SCENARIOS[name], THYMIO_SCALE, THYMIO2_IR, ThymioIRSpec(),
                             THYMIO_MIN_POST_M)}
    for name in ("obstacle", "constrained", "wall", "circle")
}
"""Scenario name -> URL robot name -> the scenario with that robot instead of its default."""
