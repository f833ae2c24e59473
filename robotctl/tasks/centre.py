"""Seed 003's task: centre the robot under a coloured patch on the ceiling.

State: the patch centroid in normalised image coordinates, ``(x / W, y / H)`` of the pixel centre
(``(u + 0.5) / W``), each in [0, 1], (0.5, 0.5) the image centre. Action: (left, right) wheel
speeds in [-1, 1], held for ``action_time_s`` (stop-and-go: the env stops the robot and senses
afterwards). Reward: minus the normalised distance ``hypot(x - 0.5, y - 0.5)`` (at most 0.71 in
view). When the patch leaves the image the episode ends (outcome ``"lost"``) with reward
``-lost_penalty``, worse than any in-view reward; the state stays the last one seen and the
episode's distance is the last one measured.
Episodes start with the patch at normalised distance ``start_distance`` from the image centre and
the robot facing one of ``orientations`` headings evenly spaced (8: 45 degrees apart), as in the
seed's real-robot test.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drivers.base import Sensors
from robotctl.common.checks import (
    MAX_STEPS,
    count,
    finite,
    require,
)
from robotctl.tasks.base import Detections, Observation, Senses, Start, Task
from robotctl.tasks.motion import Motion

MAX_IN_VIEW_REWARD = math.hypot(0.5, 0.5)


@dataclass(frozen=True)
class CentreConfig:
    """Parameters of the centre task.

    Attributes:
        colour: name of the patch colour to centre under (the classifier must know it).
        steps_per_episode: actions per episode, in [1, 10^6].
        start_distance: normalised image distance of the patch at the start, in (0, 0.5).
        orientations: number of start headings, evenly spaced over 360 degrees, in [1, 360].
        lost_penalty: reward (negated) when the patch leaves the image, > 0.71 (worse than any
            in-view reward).
    """

    colour: str = "red"
    steps_per_episode: int = 100
    start_distance: float = 0.25
    orientations: int = 8
    lost_penalty: float = 1.0

    def __post_init__(self) -> None:
        require("colour", self.colour, bool(self.colour), "a colour name")
        require("steps_per_episode", self.steps_per_episode,
                count(self.steps_per_episode, 1, MAX_STEPS), f"an integer in [1, {MAX_STEPS}]")
        require("start_distance", self.start_distance, 0 < self.start_distance < 0.5,
                "a normalised distance in (0, 0.5) (the patch must start in view)")
        require("orientations", self.orientations, count(self.orientations, 1, 360),
                "an integer in [1, 360]")
        require("lost_penalty", self.lost_penalty,
                finite(self.lost_penalty) and self.lost_penalty > MAX_IN_VIEW_REWARD,
                f"a finite number > {MAX_IN_VIEW_REWARD:.2f} (worse than any in-view reward)")


class CentreTask(Task):
    """Centre under a ceiling patch seen by an upward camera of ``image_size`` (W, H) pixels,
    each action held for ``action_time_s`` seconds."""

    name = "centre"
    state_dim = 2
    action_dim = 2
    state_bounds = (0.0, 1.0)

    def __init__(
        self, config: CentreConfig, image_size: tuple[int, int], action_time_s: float
    ) -> None:
        self.config = config
        self.senses = Senses(colours=(config.colour,))
        self.steps_per_episode = config.steps_per_episode
        self.width, self.height = image_size
        self.action_time_s = action_time_s
        self._last: Observation | None = None

    def start(self, rng: np.random.Generator) -> Start:
        k = int(rng.integers(self.config.orientations))
        heading = 2 * math.pi * k / self.config.orientations
        # The start mark is south of the patch: the patch lies world-north of the robot, so in the
        # image it appears towards north relative to the heading (image up = forward, image right =
        # the robot's right); with square pixels a metric offset (f, r) is (r / W, -f / H) in
        # normalised coordinates. Scale that direction to the start distance.
        forward, right = math.sin(heading), -math.cos(heading)
        direction = np.array([right / self.width, -forward / self.height])
        xy = 0.5 + self.config.start_distance * direction / np.hypot(*direction)
        return Start(
            label=f"orientation {k} ({math.degrees(heading):.0f} deg)",
            heading_rad=heading,
            landmark=self.config.colour,
            landmark_xy=(float(xy[0]), float(xy[1])),
        )

    def reset(self) -> None:
        self._last = None

    def act(self, action: np.ndarray, motion: Motion) -> None:
        left, right = np.clip(action, -1.0, 1.0)
        motion.drive(float(left), float(right), self.action_time_s)

    def observe(self, detections: Detections, sensors: Sensors | None) -> Observation:
        seen = detections.get(self.config.colour)
        if seen is None:
            if self._last is None:
                return Observation(
                    np.array([0.5, 0.5]),
                    -self.config.lost_penalty,
                    True,
                    "lost",
                    {"distance": math.nan},
                )
            return Observation(
                self._last.state, -self.config.lost_penalty, True, "lost", self._last.metrics
            )
        state = np.array([(seen[0] + 0.5) / self.width, (seen[1] + 0.5) / self.height])
        distance = float(math.hypot(state[0] - 0.5, state[1] - 0.5))
        self._last = Observation(state, -distance, metrics={"distance": distance})
        return self._last
