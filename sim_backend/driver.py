"""SimDriver and SimCamera: the simulator behind the real robots' interfaces.

A :class:`SimDriver` is a :class:`~drivers.base.Driver` and also the
:class:`~drivers.base.Simulation` its ``simulation`` property returns: the world's clock, the
upward camera, placing the robot, and ground-truth colour samples for calibration. It logs every
wheel command, sensor read, capture, preview and placement with its simulated time
(:attr:`SimDriver.events`) so tests can check what happened in which order (the newest
:data:`EVENT_LOG_LENGTH`).

A Khepera scenario's driver reads like the serial Khepera driver: ``proximity`` the eight IR
readings in 10-bit units (0..1023, :mod:`sim_backend.sensors`), ``wheel_speeds`` normalised, and
``odometry`` integrated from wheel encoders of 0.08 mm per pulse (from the pose of the last
placement; the serial driver's starts at its opening). It has no ``ambient`` light readings and
no camera. A Thymio in an IR arena (``sim://obstacle?robot=thymio``) reads like the
``thymio+dbus`` driver: ``proximity`` its seven ``prox.horizontal`` readings (0..4505,
:mod:`sim_backend.thymio_ir`), ``ground`` its two ``prox.ground.delta``, ``wheel_speeds``
normalised, and no odometry (nor acceleration: no accelerometer is simulated).
:attr:`SimDriver.collisions` counts the robot's bumps into walls and obstacles. A scenario with a
range finder adds its ``range_scan`` to every reading.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from drivers.base import Driver, DriverURL, Frame, Pose, Sensors, integrate_arc
from robotctl.errors import ConfigError
from sim_backend.camera import CeilingRenderer, Lighting
from sim_backend.clock import SimClock
from sim_backend.scenarios import SCENARIOS, VARIANTS, Scenario
from sim_backend.world import World

EVENT_KINDS = ("wheels", "read", "capture", "preview", "place")
PREVIEW_STREAM = 0x5EE  # the previews' noise stream beside the driver's seed
METRES_PER_PULSE = 0.08e-3  # the Khepera II's wheel encoders
FREE_MARGIN_M = 0.01  # a free start keeps this far from walls and obstacles
ROBOTS = {"thymio2": "thymio", "khepera2": "khepera"}  # RobotSpec name -> URL name
ENCODER_ROBOTS = frozenset({"khepera2"})  # whose link reports odometry from wheel encoders
EVENT_LOG_LENGTH = 10_000  # events kept (the newest): a simulator can run for days


@dataclass(frozen=True)
class SimEvent:
    """One thing done to the simulated robot.

    Attributes:
        time_s: simulated time, s.
        kind: one of :data:`EVENT_KINDS`.
        wheels: the commanded (left, right) for "wheels"; the wheels in force otherwise.
    """

    time_s: float
    kind: str
    wheels: tuple[float, float]


class SimCamera:
    """The robot's upward camera: renders the ceiling from the robot's current pose as I420."""

    def __init__(self, driver: SimDriver, renderer: CeilingRenderer, *, seed: int = 0) -> None:
        self._driver = driver
        self.renderer = renderer
        self._preview_rng = np.random.default_rng([seed, PREVIEW_STREAM])

    @property
    def size(self) -> tuple[int, int]:
        """Frame (width, height), pixels."""
        return self.renderer.camera.width, self.renderer.camera.height

    def capture(self) -> Frame:
        world = self._driver.world
        self._driver.log("capture")
        return Frame(self.renderer.render(world.pose), world.time_s)

    def preview(self) -> Frame:
        """A frame for display, with noise from a stream of its own: taking previews never
        changes the frames ``capture`` renders, so a run watched gives a run's numbers."""
        world = self._driver.world
        self._driver.log("preview")
        return Frame(self.renderer.render(world.pose, rng=self._preview_rng), world.time_s)

    def close(self) -> None:
        """Nothing to release."""


class SimDriver(Driver):
    """A simulated robot in ``scenario``; see the module docstring.

    Args:
        url: the URL text, used in messages.
        scenario: arena, robot, ceiling patches and camera.
        seed: seeds the camera's, the range finder's and the IR ring's noise.
        realtime: ``clock.sleep`` also waits the wall time it simulates.
        noise_std: camera noise, standard deviation in 8-bit levels.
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
        self.world = World(scenario.robot, width_m=scenario.width_m, height_m=scenario.height_m,
                           walls=scenario.walls, circles=scenario.circles,
                           wall_radius_m=scenario.wall_radius_m)
        self.world.place(scenario.start)
        self.events: collections.deque[SimEvent] = collections.deque(maxlen=EVENT_LOG_LENGTH)
        self._camera: SimCamera | None = None
        if scenario.camera is not None:
            renderer = CeilingRenderer(scenario.camera, scenario.patches,
                                       lighting=Lighting(noise_std=noise_std), seed=seed)
            self._camera = SimCamera(self, renderer, seed=seed)
        self.ir = scenario.ir.make(self.world, seed=seed) if scenario.ir is not None else None
        self._clock = SimClock(self.world, realtime=realtime)
        self._scan_rng = np.random.default_rng(seed)
        self._pulses = (0, 0)
        self._odometry: Pose = self.world.pose

    # -- Driver -------------------------------------------------------------------------------
    def _set_wheels(self, left: float, right: float) -> None:
        self.world.wheels = (left, right)
        self.log("wheels")

    def _read(self) -> Sensors:
        self.log("read")
        finder = self.scenario.range_finder
        scan = () if finder is None else tuple(
            finder.scan(self.world.segments, self.pose, self._scan_rng).tolist())
        if self.ir is None:
            return Sensors(
                time_s=self.world.time_s, wheel_speeds=self.measured_wheels(),
                odometry=self.pose, range_scan=scan,
            )
        odometry = None
        if self.world.robot.name in ENCODER_ROBOTS:
            odometry = self._encoder_odometry()
        return Sensors(time_s=self.world.time_s, proximity=self.ir.read(),
                       ground=self.ir.ground(), wheel_speeds=self.measured_wheels(),
                       odometry=odometry, range_scan=scan)

    def _encoder_odometry(self) -> Pose:
        pulses = tuple(int(math.floor(t / METRES_PER_PULSE)) for t in self.world.wheel_travel_m)
        d_left, d_right = ((p - q) * METRES_PER_PULSE for p, q in zip(pulses, self._pulses,
                                                                        strict=True))
        self._pulses = pulses
        self._odometry = integrate_arc(self._odometry, d_left, d_right,
                                       self.world.robot.wheel_base_m)
        return self._odometry

    def _close(self) -> None:
        """Nothing to release: the world is garbage-collected."""

    @property
    def simulation(self) -> SimDriver:
        return self

    # -- Simulation ---------------------------------------------------------------------------
    @property
    def clock(self) -> SimClock:
        return self._clock

    @property
    def camera(self) -> SimCamera:
        if self._camera is None:
            raise ConfigError(f"{self.url}: this scenario has no camera (a "
                              f"{self.scenario.robot.name} with IR sensors)")
        return self._camera

    @property
    def collisions(self) -> int:
        """Times the robot has started touching a wall or an obstacle since the driver opened."""
        return self.world.collisions

    def place(self, pose: Pose, *, seed: int | None = None) -> None:
        self.world.place(pose)
        self._clock.align()
        if seed is not None:
            if self._camera is not None:
                self._camera.renderer.reseed(seed)
            if self.ir is not None:
                self.ir.reseed(seed)
            self._scan_rng = np.random.default_rng(seed)
        self._odometry = self.world.pose
        self._pulses = tuple(int(math.floor(t / METRES_PER_PULSE))
                             for t in self.world.wheel_travel_m)
        self.log("place")

    def free_pose(self, xy: tuple[float, float], heading_rad: float) -> Pose:
        """A collision-free pose (at least 10 mm from everything) facing ``heading_rad``: the
        arena point at fractions ``xy`` of its width and height if free, else the first free
        one on a 5 mm grid in growing squares around it."""
        w = self.world
        x0, y0 = xy[0] * w.width_m, xy[1] * w.height_m
        step = 0.005
        for ring in range(int(max(w.width_m, w.height_m) / step) + 1):
            for i in range(-ring, ring + 1):
                for j in range(-ring, ring + 1):
                    if max(abs(i), abs(j)) != ring:
                        continue
                    x, y = x0 + i * step, y0 + j * step
                    if w.is_free(x, y, FREE_MARGIN_M):
                        return (x, y, heading_rad)
        raise ConfigError(f"{self.url}: no free place for the robot in this arena")

    def scenario_pose(self, index: int) -> Pose:
        """The scenario's start pose ``index`` (modulo how many it has)."""
        starts = self.scenario.starts or (self.scenario.start,)
        return starts[index % len(starts)]

    def pose_for_view(
        self, landmark: str, image_xy: tuple[float, float], heading_rad: float
    ) -> Pose:
        patch = next((p for p in self.scenario.patches if p.name == landmark), None)
        if patch is None:
            raise ConfigError(f"{self.url}: no {landmark!r} patch in this scenario "
                              f"(patches: {', '.join(p.name for p in self.scenario.patches)})")
        cam = self.scenario.camera
        h = cam.ceiling_height_m
        right = (image_xy[0] * cam.width - 0.5 - cam.cx) / cam.fx * h
        forward = -(image_xy[1] * cam.height - 0.5 - cam.cy) / cam.fy * h
        c, s = math.cos(heading_rad), math.sin(heading_rad)
        px, py = patch.centre_m
        # the patch is at pos + forward * (c, s) + right * (s, -c)
        return (px - forward * c - right * s, py - forward * s + right * c, heading_rad)

    def calibration_samples(self, colours: Sequence[str] = ()) -> dict[str, np.ndarray]:
        """Sample each patch from three poses near it under gains 0.85, 1.0 and 1.15."""
        renderer = self.camera.renderer
        patches = {p.name: p for p in self.scenario.patches}
        unknown = [c for c in colours if c not in patches]
        if unknown:
            raise ConfigError(f"{self.url}: no {unknown[0]!r} patch in this scenario "
                              f"(patches: {', '.join(patches)})")
        samples = {}
        for colour in colours or tuple(patches):
            x, y = patches[colour].centre_m
            parts = []
            for k, gain in enumerate((0.85, 1.0, 1.15)):
                pose = (x + 0.05 * (k - 1), y, k * 2.0)
                parts.append(renderer.sample_patches(pose, Lighting(gain=gain))[colour])
            samples[colour] = np.concatenate(parts)
        return samples

    # -- observation --------------------------------------------------------------------------
    @property
    def pose(self) -> Pose:
        """The robot's true pose (x m, y m, heading rad)."""
        return self.world.pose

    @property
    def commands(self) -> list[tuple[float, float, float]]:
        """Every wheel command as ``(time_s, left, right)``."""
        return [(e.time_s, *e.wheels) for e in self.events if e.kind == "wheels"]

    def measured_wheels(self) -> tuple[float, float]:
        """(left, right) wheel speeds the body moves with, normalised like commands: what wheel
        encoders would report (near 0 for a robot pinned against a wall, whatever its command)."""
        spec = self.world.robot
        (vx, vy), heading = self.world.body.velocity, self.world.body.angle
        forward = vx * math.cos(heading) + vy * math.sin(heading)
        turn = self.world.body.angular_velocity * spec.wheel_base_m / 2
        return (
            float((forward - turn) / spec.max_speed_mps),
            float((forward + turn) / spec.max_speed_mps),
        )

    def log(self, kind: str) -> None:
        """Record an event of ``kind`` at the current simulated time."""
        self.events.append(SimEvent(self.world.time_s, kind, self.world.wheels))


def open_url(url: DriverURL, *, realtime: bool = False) -> SimDriver:
    """``sim://<scenario>?seed=N&noise=S&robot=R``: a simulated robot in a named scenario
    (``robot``, if given: ``thymio`` or ``khepera``, the scenario's robot or one of its
    :data:`~sim_backend.scenarios.VARIANTS`: a Thymio in the Khepera's IR arenas)."""
    scenario = SCENARIOS.get(url.host)
    if scenario is None:
        raise ConfigError(
            f"driver URL {url.text!r}: unknown scenario {url.host!r}, expected one of "
            + ", ".join(sorted(SCENARIOS))
        )
    robot = url.take("robot")
    has = ROBOTS[scenario.robot.name]
    variants = VARIANTS.get(url.host, {})
    if robot is not None and robot != has:
        if robot not in variants:
            raise ConfigError(f"driver URL {url.text!r}: robot {robot!r}: the {url.host} "
                              f"scenario simulates a {' or a '.join((has, *variants))}")
        scenario = variants[robot]
    seed = url.take_int("seed", 0, lo=0)
    noise = url.take_float("noise", 2.0, lo=0.0, hi=50.0)
    url.finish()
    return SimDriver(url.text, scenario, seed=seed, realtime=realtime, noise_std=noise)
