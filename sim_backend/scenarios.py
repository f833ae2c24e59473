"""Named simulated set-ups: the arena, the ceiling patches and the camera for each task."""

from __future__ import annotations

from dataclasses import dataclass, field

from sim_backend.camera import CeilingPatch, PinholeCamera
from sim_backend.robots import THYMIO2, RobotSpec


@dataclass(frozen=True)
class Scenario:
    """Everything a simulated run needs besides its seed.

    Attributes:
        robot: the simulated robot.
        width_m, height_m: arena size, m (walls on the border).
        patches: coloured discs on the ceiling.
        camera: the upward camera (its ``ceiling_height_m`` is the ceiling above the lens).
        start: the robot's pose when the world is built, (x m, y m, heading rad).
    """

    robot: RobotSpec
    width_m: float
    height_m: float
    patches: tuple[CeilingPatch, ...]
    camera: PinholeCamera = field(default_factory=PinholeCamera)
    start: tuple[float, float, float] = (2.0, 2.0, 0.0)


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
}
