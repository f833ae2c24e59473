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
}
