"""SimDriver and SimCamera: the simulator behind the real robots' interfaces."""

from __future__ import annotations

import math

from drivers.base import Driver, DriverURL, Frame, Sensors
from robotctl.errors import ConfigError
from sim_backend.camera import CeilingRenderer, Lighting
from sim_backend.clock import SimClock
from sim_backend.scenarios import SCENARIOS, Scenario
from sim_backend.world import Pose, World


class SimCamera:
    """The robot's upward camera: renders the ceiling from the robot's current pose as I420."""

    def __init__(self, world: World, renderer: CeilingRenderer) -> None:
        self.world = world
        self.renderer = renderer

    def capture(self) -> Frame:
        return Frame(self.renderer.render(self.world.pose), self.world.time_s)

    def close(self) -> None:
        """Nothing to release."""


class SimDriver(Driver):
    """A simulated robot. ``clock`` advances its world; ``camera`` sees its ceiling.

    Every wheel command is recorded in ``commands`` as ``(time_s, left, right)``.
    """

    def __init__(
        self,
        url: str,
        scenario: Scenario,
        *,
        seed: int = 0,
        realtime: bool = False,
        noise_std: float = 2.0,
    ) -> None:
        super().__init__(url)
        self.scenario = scenario
        self.world = World(scenario.robot, width_m=scenario.width_m, height_m=scenario.height_m)
        self.world.place(scenario.start)
        self.clock = SimClock(self.world, realtime=realtime)
        renderer = CeilingRenderer(
            scenario.camera, scenario.patches, lighting=Lighting(noise_std=noise_std), seed=seed
        )
        self.camera = SimCamera(self.world, renderer)
        self.commands: list[tuple[float, float, float]] = []

    def _set_wheels(self, left: float, right: float) -> None:
        self.world.wheels = (left, right)
        self.commands.append((self.world.time_s, left, right))

    def _read(self) -> Sensors:
        left, right = self.world.wheels
        return Sensors(
            time_s=self.world.time_s, wheel_speeds=(left, right), odometry=self.world.pose
        )

    def _close(self) -> None:
        """Nothing to release: the world is garbage-collected."""

    @property
    def pose(self) -> Pose:
        """The robot's true pose (x m, y m, heading rad)."""
        return self.world.pose

    def place_for_view(
        self, colour: str, image_xy: tuple[float, float], heading_rad: float
    ) -> None:
        """Put the robot, facing ``heading_rad``, where patch ``colour`` appears at ``image_xy``.

        ``image_xy`` is in normalised image coordinates: (0, 0) the top-left corner, (1, 1) the
        bottom-right, (0.5, 0.5) the centre.
        """
        patch = next((p for p in self.scenario.patches if p.name == colour), None)
        if patch is None:
            raise ConfigError(f"{self.url}: no {colour!r} patch in this scenario")
        cam = self.scenario.camera
        h = cam.ceiling_height_m
        right = (image_xy[0] * cam.width - 0.5 - cam.cx) / cam.fx * h
        forward = -(image_xy[1] * cam.height - 0.5 - cam.cy) / cam.fy * h
        c, s = math.cos(heading_rad), math.sin(heading_rad)
        px, py = patch.centre_m
        # the patch is at pos + forward * (c, s) + right * (s, -c)
        self.world.place((px - forward * c - right * s, py - forward * s + right * c, heading_rad))


def open_url(url: DriverURL, *, realtime: bool = False) -> SimDriver:
    """``sim://<scenario>?seed=N&noise=S``: a simulated robot in a named scenario."""
    scenario = SCENARIOS.get(url.host)
    if scenario is None:
        raise ConfigError(
            f"driver URL {url.text!r}: unknown scenario {url.host!r}, expected one of "
            + ", ".join(sorted(SCENARIOS))
        )
    seed = url.take_int("seed", 0, lo=0)
    noise = url.take_float("noise", 2.0, lo=0.0, hi=50.0)
    url.finish()
    return SimDriver(url.text, scenario, seed=seed, realtime=realtime, noise_std=noise)
