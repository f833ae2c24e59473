"""The task contract :class:`robotctl.loop.env.RobotEnv` runs.

A task declares what it senses (:class:`Senses`), gives each episode's start (:class:`Start`),
turns each step's sensing into an :class:`Observation`, and carries out its own actions through a
:class:`~robotctl.tasks.motion.Motion` (timed wheels, a move completed by odometry, ...). The env
stops the robot and senses after every action; a task never does.
"""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from drivers.base import Pose, Sensors
from robotctl.errors import ConfigError
from robotctl.supervised.deds import Deds
from robotctl.tasks.motion import Motion

Detections = dict[str, tuple[float, float] | None]
"""Colour name -> centroid (x, y) in full-resolution pixels, or None when not seen."""

SENSOR_FIELDS = tuple(f.name for f in dataclasses.fields(Sensors) if f.name != "time_s")


@dataclass(frozen=True)
class Senses:
    """What a task needs sensed after every action.

    Attributes:
        colours: landmark colours the camera must find; empty: the task uses no camera.
        sensors: :class:`~drivers.base.Sensors` fields it reads; empty: no ``driver.read()``
            per step (on a Thymio a read costs ~30 ms).
    """

    colours: tuple[str, ...] = ()
    sensors: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        unknown = [s for s in self.sensors if s not in SENSOR_FIELDS]
        if unknown:
            raise ConfigError(f"unknown sensor {unknown[0]!r}, expected one of {SENSOR_FIELDS}")


@dataclass(frozen=True)
class Start:
    """Where an episode starts: a robot pose, or for landmark tasks where the landmark appears.

    A simulator places the robot there; on a real robot a :class:`~robotctl.loop.env.Resetter` asks
    a person to.

    Attributes:
        label: how a person is told, e.g. "orientation 2 (90 deg)".
        heading_rad: the robot's heading, rad (world frame for ``pose``, else relative to the
            landmark's start mark).
        pose: absolute pose (x m, y m, heading rad), or None for a landmark start.
        landmark: colour of the landmark that fixes the start, or None.
        landmark_xy: where it appears, normalised image coordinates in [0, 1].
        free_xy: anywhere free near this point, fractions in [0, 1] of the arena's width and
            height, facing ``heading_rad``, or None.
        marked: the arena's start mark number ``marked`` (modulo how many it has; the wall
            course's marks are by a wall, facing along it), or None.
    """

    label: str
    heading_rad: float
    pose: Pose | None = None
    landmark: str | None = None
    landmark_xy: tuple[float, float] | None = None
    free_xy: tuple[float, float] | None = None
    marked: int | None = None


@dataclass(frozen=True)
class Observation:
    """What the task makes of one sensing step.

    Attributes:
        state: the learner's input vector.
        reward: reward for the transition that ended here (meaningless on an episode's first step).
        terminal: the episode ends here (no bootstrapping past it).
        outcome: why it ended when terminal, e.g. "lost"; "" otherwise.
        metrics: task figures recorded per step, e.g. {"distance": 0.12}.
    """

    state: np.ndarray
    reward: float
    terminal: bool = False
    outcome: str = ""
    metrics: dict[str, float] = field(default_factory=dict)


class Task(ABC):
    """A learning task: ``start`` and ``reset`` an episode, ``act``, then ``observe``."""

    name: str
    state_dim: int
    action_dim: int
    """Actions are vectors of normalised wheel commands, each component in [-1, 1]."""
    state_bounds: tuple[float, float] = (-math.inf, math.inf)
    """Lower and upper bound of every state component (a Gymnasium adapter's space)."""
    steps_per_episode: int
    senses: Senses
    deds: Deds | None = None
    """Discrete-event tasks: their state layout and action mask
    (:mod:`robotctl.supervised.deds`)."""
    uses_camera: bool = True
    """Whether the task may need the camera (false: the env opens none; ``senses.colours`` is
    empty). :func:`robotctl.runs.build.build_env` opens one only if this holds and the task senses
    colours."""

    @abstractmethod
    def start(self, rng: np.random.Generator) -> Start:
        """Where the next episode starts (``rng``: that episode's own stream)."""

    @abstractmethod
    def reset(self) -> None:
        """Forget the previous episode (called after the robot is at its start)."""

    @abstractmethod
    def act(self, action: np.ndarray, motion: Motion) -> None:
        """Carry out ``action`` (the env stops the robot afterwards)."""

    @abstractmethod
    def observe(self, detections: Detections, sensors: Sensors | None) -> Observation:
        """Turn one step's detections and sensor reading (None if the task reads no sensors)
        into an observation."""
