"""Named simulated set-ups: the arena, walls, sensors, ceiling patches and camera for each task."""

from __future__ import annotations

from dataclasses import dataclass, field

from sim_backend.camera import CeilingPatch, PinholeCamera
from sim_backend.corridor import CORRIDOR_START, corridor_walls
from sim_backend.rangefinder import RangeFinder
from sim_backend.robots import THYMIO2, RobotSpec
from sim_backend.world import Wall


@dataclass(frozen=True)
class Scenario:
    """Everything a simulated run needs besides its seed.

    Attributes:
        robot: the simulated robot.
        width_m, height_m: arena size, m (walls on the border).
        patches: coloured discs on the ceiling.
        camera: the upward camera (its ``ceiling_height_m`` is the ceiling above the lens).
        start: the robot's pose when the world is built, (x m, y m, heading rad).
        walls: static walls inside the arena.
        range_finder: the robot's laser scanner, or None (no ``range_scan`` in readings).
    """

    robot: RobotSpec
    width_m: float
    height_m: float
    patches: tuple[CeilingPatch, ...]
    camera: PinholeCamera = field(default_factory=PinholeCamera)
    start: tuple[float, float, float] = (2.0, 2.0, 0.0)
    walls: tuple[Wall, ...] = ()
    range_finder: RangeFinder | None = None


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
