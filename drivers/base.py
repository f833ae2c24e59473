"""The Driver contract every robot link implements, the records it returns, and ``open_driver``.

A backend subclasses :class:`Driver` and provides three methods:

* ``_set_wheels(left, right)``: command normalised wheel speeds, already checked to lie in [-1, 1];
* ``_read() -> Sensors``: one reading of every sensor the link has;
* ``_close()``: release the link. The motors have already been stopped (or that was tried).

It may override ``stop()`` when the link has a cheaper stop than ``_set_wheels(0, 0)``.
The public methods (``set_wheels``, ``stop``, ``read``, ``close``) add the checks every backend
shares: range validation, use-after-close, and the rule that ``close()`` stops the motors first.
Failures raise subclasses of :class:`robotctl.errors.DriverError` naming the link.

A camera is anything with ``capture() -> Frame`` and ``close()`` (:class:`Camera`).

A simulator's driver also offers :class:`Simulation` through :attr:`Driver.simulation` (its own
clock and camera, placing the robot, ground-truth colour samples); a real robot's is ``None``. That
one declared attribute is how the controller tells them apart.
"""

from __future__ import annotations

import importlib
import logging
import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, Self
from urllib.parse import parse_qsl, urlsplit

import numpy as np

from drivers.clock import Clock, RealClock
from robotctl.errors import ConfigError, DriverError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Sensors:
    """One reading of a robot's sensors. Empty tuples mean the robot has no such sensor.

    Attributes:
        time_s: when the reading was taken, seconds on the driver's clock.
        proximity: horizontal IR proximity, robot units (Thymio 0..~4500, Khepera 0..1023).
        ground: ground IR sensors, robot units.
        wheel_speeds: measured (left, right) speed, normalised like commands (about [-1, 1]).
        acceleration: accelerometer (x, y, z), robot units.
        ambient: ambient light per IR sensor, robot units.
        odometry: (x m, y m, heading rad) from wheel encoders or the simulator, if known.
        range_scan: distances in m of a range scanner, if the robot has one.
    """

    time_s: float
    proximity: tuple[float, ...] = ()
    ground: tuple[float, ...] = ()
    wheel_speeds: tuple[float, float] = (0.0, 0.0)
    acceleration: tuple[float, ...] = ()
    ambient: tuple[float, ...] = ()
    odometry: tuple[float, float, float] | None = None
    range_scan: tuple[float, ...] = ()


@dataclass(frozen=True)
class Frame:
    """A camera frame in I420 (YUV 4:2:0 planar) layout.

    Attributes:
        data: ``(H * 3 // 2, W)`` uint8 array: ``H`` rows of Y, then U and V (each ``H/2 x W/2``)
            packed row after row in the remaining ``H / 2`` rows.
        timestamp_s: capture time, seconds on the camera's clock.
    """

    data: np.ndarray
    timestamp_s: float = 0.0

    def __post_init__(self) -> None:
        d = self.data
        if d.dtype != np.uint8 or d.ndim != 2 or d.shape[0] % 6 or d.shape[1] % 2:
            raise ValueError(
                f"an I420 frame is a (H*3/2, W) uint8 array with H a multiple of 4 and even W, "
                f"got {d.dtype} {d.shape}"
            )

    @property
    def width(self) -> int:
        return self.data.shape[1]

    @property
    def height(self) -> int:
        return self.data.shape[0] * 2 // 3

    @property
    def y(self) -> np.ndarray:
        """Luma plane, ``(H, W)``."""
        return self.data[: self.height]

    @property
    def u(self) -> np.ndarray:
        """Cb plane, ``(H/2, W/2)``."""
        h, w = self.height, self.width
        return self.data[h : h + h // 4].reshape(h // 2, w // 2)

    @property
    def v(self) -> np.ndarray:
        """Cr plane, ``(H/2, W/2)``."""
        h, w = self.height, self.width
        return self.data[h + h // 4 :].reshape(h // 2, w // 2)


class Camera(Protocol):
    """What the controller needs of a camera: frames on demand, and a way to let go.

    ``capture`` is the sensing frame, taken after the robot stopped. ``preview`` is a frame for
    display only (``robotctl view``), taken between sensings, possibly while the robot moves:
    it never changes what a later ``capture`` returns, and is None when the camera has no frame
    between its sensing ones (a replay of recorded frames).
    """

    def capture(self) -> Frame: ...

    def preview(self) -> Frame | None: ...

    def close(self) -> None: ...


Pose = tuple[float, float, float]
"""(x m, y m, heading rad counter-clockwise from world +x)."""


class Simulation(Protocol):
    """What a simulated robot offers besides the Driver contract (``Driver.simulation``)."""

    @property
    def clock(self) -> Clock:
        """The world's time: ``sleep`` advances the simulation."""
        ...

    @property
    def camera(self) -> Camera:
        """The robot's simulated camera."""
        ...

    def place(self, pose: Pose, *, seed: int | None = None) -> None:
        """Put the robot at rest at ``pose``; ``seed`` reseeds the world's sensor noise."""
        ...

    def pose_for_view(
        self, landmark: str, image_xy: tuple[float, float], heading_rad: float
    ) -> Pose:
        """The pose, facing ``heading_rad``, from which ``landmark`` appears at ``image_xy``
        (normalised image coordinates, (0.5, 0.5) the centre). ConfigError if there is none."""
        ...

    def free_pose(self, xy: tuple[float, float], heading_rad: float) -> Pose:
        """A collision-free pose near the point at fractions ``xy`` of the arena, facing
        ``heading_rad``."""
        ...

    def scenario_pose(self, index: int) -> Pose:
        """The arena's start pose ``index`` (modulo how many it has)."""
        ...

    def calibration_samples(self, colours: Sequence[str] = ()) -> dict[str, np.ndarray]:
        """``(N, 3)`` uint8 Y, U, V samples of each landmark colour (all when empty), taken the
        way a user calibrates a real camera. ConfigError for a colour the world does not have."""
        ...


def integrate_arc(pose: Pose, d_left: float, d_right: float, wheel_base_m: float) -> Pose:
    """``pose`` advanced along the arc that wheel travels ``d_left``, ``d_right`` (m) describe
    for a differential drive of ``wheel_base_m``; the chord of the arc, exact when both wheels
    kept constant speeds (odometry from wheel encoders)."""
    distance = (d_left + d_right) / 2
    turn = (d_right - d_left) / wheel_base_m
    chord = distance if abs(turn) < 1e-9 else distance * math.sin(turn / 2) / (turn / 2)
    x, y, heading = pose
    mid = heading + turn / 2
    return (x + chord * math.cos(mid), y + chord * math.sin(mid),
            math.remainder(heading + turn, math.tau))


def check_wheel(name: str, value: float) -> float:
    """Return ``value`` as float if it is a finite normalised wheel speed in [-1, 1], else raise."""
    v = float(value)
    if not math.isfinite(v) or not -1.0 <= v <= 1.0:
        raise ValueError(f"{name} wheel speed must be in [-1, 1], got {value!r}")
    return v


class Driver(ABC):
    """A robot link: normalised wheel commands in, :class:`Sensors` out (see the module doc)."""

    def __init__(self, url: str) -> None:
        self.url = url
        self._closed = False

    # -- what a backend provides -------------------------------------------------------------
    @abstractmethod
    def _set_wheels(self, left: float, right: float) -> None: ...

    @abstractmethod
    def _read(self) -> Sensors: ...

    @abstractmethod
    def _close(self) -> None: ...

    # -- the public contract -------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def simulation(self) -> Simulation | None:
        """The simulator behind this link (see :class:`Simulation`); ``None`` for a robot."""
        return None

    def _check_open(self) -> None:
        if self._closed:
            raise DriverError(f"{self.url}: driver is closed")

    def set_wheels(self, left: float, right: float) -> None:
        """Command both wheels; ``left`` and ``right`` are normalised speeds in [-1, 1]."""
        left, right = check_wheel("left", left), check_wheel("right", right)
        self._check_open()
        self._set_wheels(left, right)

    def stop(self) -> None:
        """Stop both motors."""
        self._check_open()
        self._set_wheels(0.0, 0.0)

    def read(self) -> Sensors:
        """Read every sensor the link has, in one round trip where the link allows it."""
        self._check_open()
        return self._read()

    def close(self) -> None:
        """Stop the motors (best effort), then release the link. Safe to call twice."""
        if self._closed:
            return
        try:
            self.stop()
        except DriverError as e:
            log.warning("could not stop the motors while closing: %s", e)  # e names the link
        finally:
            self._closed = True
            self._close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.url}{' closed' if self._closed else ''}>"


@dataclass
class DriverURL:
    """A parsed driver URL, ``scheme://host/path?key=value``, whose options are taken one by one.

    Every option must be taken (``take_*``) before :meth:`finish`, which rejects the rest, so a
    misspelt option is an error rather than silently ignored.
    """

    text: str
    scheme: str
    host: str
    path: str
    params: dict[str, str] = field(default_factory=dict)

    @classmethod
    def parse(cls, text: str) -> DriverURL:
        parts = urlsplit(text)
        if not parts.scheme or "://" not in text:
            raise ConfigError(f"driver URL {text!r}: expected scheme://..., e.g. sim://centre")
        params: dict[str, str] = {}
        for key, value in parse_qsl(parts.query, keep_blank_values=True):
            if key in params:
                raise ConfigError(f"driver URL {text!r}: option {key!r} given twice")
            params[key] = value
        return cls(text, parts.scheme, parts.netloc, parts.path, params)

    def take(self, key: str, default: str | None = None) -> str | None:
        return self.params.pop(key, default)

    def take_int(
        self,
        key: str,
        default: int,
        *,
        lo: int | None = None,
        hi: int | None = None,
        allowed: tuple[int, ...] | None = None,
    ) -> int:
        raw = self.params.pop(key, None)
        if raw is None:
            return default
        try:
            value = int(raw)
        except ValueError:
            raise ConfigError(
                f"driver URL {self.text!r}: {key} must be an integer, got {raw!r}"
            ) from None
        if allowed is not None and value not in allowed:
            raise ConfigError(
                f"driver URL {self.text!r}: {key} must be one of {allowed}, got {value}"
            )
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise ConfigError(
                f"driver URL {self.text!r}: {key} must be in [{lo}, {hi}], got {value}"
            )
        return value

    def take_float(self, key: str, default: float, *, lo: float, hi: float) -> float:
        raw = self.params.pop(key, None)
        if raw is None:
            return default
        try:
            value = float(raw)
        except ValueError:
            raise ConfigError(
                f"driver URL {self.text!r}: {key} must be a number, got {raw!r}"
            ) from None
        if not lo <= value <= hi:
            raise ConfigError(
                f"driver URL {self.text!r}: {key} must be in [{lo}, {hi}], got {value}"
            )
        return value

    def finish(self) -> None:
        if self.params:
            raise ConfigError(
                f"driver URL {self.text!r}: unknown option(s) {', '.join(sorted(self.params))}"
            )


# scheme -> "module:function(DriverURL, **kwargs) -> Driver"; imported only when used.
def clock_for(driver: Driver) -> Clock:
    """The clock that drives ``driver``'s world: a simulator's own, else real time."""
    sim = driver.simulation
    return sim.clock if sim is not None else RealClock()


SCHEMES: dict[str, str] = {
    "sim": "sim_backend.driver:open_url",
    "thymio+dbus": "drivers.thymio_dbus:open_url",
    "thymio+serial": "drivers.thymio_direct:open_serial",
    "thymio+tcp": "drivers.thymio_direct:open_tcp",
    "khepera+serial": "drivers.khepera_serial:open_url",
}


def open_driver(url: str, **options: Any) -> Driver:
    """Open the robot link a URL names, e.g. ``open_driver("sim://centre?seed=0")``.

    Schemes: ``sim://<task>?seed=N``, ``thymio+dbus://session/<node>`` or
    ``thymio+dbus://system/<node>`` (``?address=`` for an explicit bus),
    ``thymio+serial:///dev/ttyACM0`` (a Thymio's USB port, better its
    ``/dev/serial/by-id/usb-...`` name; ``?node=<id>`` when a Wireless dongle answers for several
    robots), ``thymio+tcp://host:port`` (asebaplayground's robot or a serial-to-TCP bridge; port
    33333 by default), both with ``max_speed``, ``watchdog_ms`` and ``timeout_s`` as
    ``thymio+dbus`` (see :mod:`drivers.thymio_direct`),
    ``khepera+serial:///dev/ttyUSB0?baud=38400``. ``options`` go to the backend.
    Raises ConfigError for a malformed URL and DriverError when the link cannot be opened.
    """
    parsed = DriverURL.parse(url)
    target = SCHEMES.get(parsed.scheme)
    if target is None:
        raise ConfigError(
            f"driver URL {url!r}: unknown scheme {parsed.scheme!r}, expected one of "
            + ", ".join(sorted(SCHEMES))
        )
    module, func = target.split(":")
    return getattr(importlib.import_module(module), func)(parsed, **options)
