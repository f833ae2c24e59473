"""The task contract the controller loop runs."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from drivers.base import Sensors

Detections = dict[str, tuple[float, float] | None]
"""Colour name -> centroid (x, y) in full-resolution pixels, or None when not seen."""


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


@dataclass(frozen=True)
class Placement:
    """Where an episode starts: a named landmark at a normalised image point, robot heading.

    A simulator places the robot there; on a real robot the tester is asked to.
    """

    colour: str
    image_xy: tuple[float, float]
    heading_rad: float
    label: str


class Task(ABC):
    """A learning task: ``reset`` an episode, then ``observe`` after every action."""

    name: str
    state_dim: int
    action_dim: int
    steps_per_episode: int
    colours: tuple[str, ...]

    @abstractmethod
    def placement(self, episode: int, rng: np.random.Generator) -> Placement:
        """Where episode ``episode`` (0-based) starts."""

    @abstractmethod
    def reset(self) -> None:
        """Forget the previous episode (called after the robot is placed)."""

    @abstractmethod
    def observe(self, detections: Detections, sensors: Sensors) -> Observation:
        """Turn one step's detections and sensor reading into an observation."""

    @abstractmethod
    def wheels(self, action: np.ndarray) -> tuple[float, float]:
        """Normalised (left, right) wheel speeds for an action."""
