"""The controller: one stop-and-go control step, episodes, and the reset protocol.

One step (design.md): capture a frame and read the sensors, let the task turn them into a state
and reward, offer the experience to the learner thread, choose the next action from the current
snapshot, drive for ``action_time_s``, stop, repeat. Stopping before sensing means the state the
learner sees is the result of the action just taken (the seed's fix for the delayed state).

Safety: every way out of :meth:`Controller.run` (normal end, exception, Ctrl-C, SIGTERM turned into
KeyboardInterrupt by the CLI, a lost link) passes through a ``finally`` that stops the motors; the
caller still closes the driver, which stops them again.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from drivers.base import Camera, Driver
from robotctl.clock import Clock
from robotctl.errors import DriverError
from robotctl.explore import Explorer
from robotctl.learners.base import Experience
from robotctl.learning import LearnerThread
from robotctl.tasks.base import Observation, Placement, Task
from robotctl.vision import ColourClassifier

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LoopConfig:
    """Timing of the control loop.

    Attributes:
        action_time_s: how long each action is driven before the wheels stop, s.
        settle_time_s: pause after stopping before the frame is captured, s (0 in simulation).
    """

    action_time_s: float = 0.5
    settle_time_s: float = 0.0


@dataclass(frozen=True)
class EpisodeResult:
    """What one episode did; the rows of ``summary.json``'s ``episodes``.

    ``final_distance``/``mean_distance`` are the task's ``distance`` metric at the last step and
    averaged over the episode's steps; ``explore_p`` is the mean probability of a random action.
    """

    index: int
    steps: int
    final_distance: float
    mean_distance: float
    return_: float
    outcome: str
    explore_p: float
    start: str

    def to_json(self) -> dict:
        d = asdict(self)
        d["return"] = d.pop("return_")
        return d


def ask_tester(placement: Placement) -> None:
    """Reset protocol on a real robot: ask the tester to put the robot at the start mark."""
    input(f"Put the robot on the start mark, {placement.label}, then press Enter ")


class Controller:
    """Runs episodes of ``task`` with a robot, a camera and a learner in the background.

    Args:
        driver: the robot link (not closed here: the caller owns it).
        camera: frames for the classifier.
        classifier: colour LUT that turns frames into landmark positions.
        task: state, reward, termination and start placement.
        learner: the background learner thread (started by the caller).
        explorer: picks the action from the current policy.
        clock: the driver's clock (``robotctl.clock.clock_for(driver)``).
        rng: randomness of placements and exploration.
        config: loop timing.
        place: how a start placement is achieved; default: the simulator's ``place_for_view``
            if the driver has one, else :func:`ask_tester`.
    """

    def __init__(
        self,
        *,
        driver: Driver,
        camera: Camera,
        classifier: ColourClassifier,
        task: Task,
        learner: LearnerThread,
        explorer: Explorer,
        clock: Clock,
        rng: np.random.Generator,
        config: LoopConfig = LoopConfig(),
        place: Callable[[Placement], None] | None = None,
    ) -> None:
        self.driver, self.camera, self.classifier = driver, camera, classifier
        self.task, self.learner, self.explorer = task, learner, explorer
        self.clock, self.rng, self.config = clock, rng, config
        if place is None:
            sim_place = getattr(driver, "place_for_view", None)
            place = (
                (lambda p: sim_place(p.colour, p.image_xy, p.heading_rad))
                if sim_place
                else ask_tester
            )
        self.place = place
        self.steps = 0

    def sense(self) -> Observation:
        frame = self.camera.capture()
        return self.task.observe(self.classifier.centroids(frame), self.driver.read())

    def act(self, action: np.ndarray) -> None:
        """Stop-and-go: drive ``action`` for ``action_time_s``, then stop (and settle)."""
        self.driver.set_wheels(*self.task.wheels(action))
        self.clock.sleep(self.config.action_time_s)
        self.driver.stop()
        if self.config.settle_time_s > 0:
            self.clock.sleep(self.config.settle_time_s)

    def episode(self, index: int) -> EpisodeResult:
        placement = self.task.placement(index, self.rng)
        self.place(placement)
        self.task.reset()
        obs = self.sense()
        distances, total, p_sum, steps = [], 0.0, 0.0, 0
        outcome = obs.outcome if obs.terminal else "timeout"
        while not obs.terminal and steps < self.task.steps_per_episode:
            action, p = self.explorer.choose(self.learner.current(), obs.state, self.rng)
            self.act(action)
            nxt = self.sense()
            self.learner.offer(
                Experience(
                    obs.state, np.asarray(action, float), nxt.reward, nxt.state, nxt.terminal
                )
            )
            steps += 1
            total += nxt.reward
            p_sum += p
            distances.append(nxt.metrics.get("distance", math.nan))
            if nxt.terminal:
                outcome = nxt.outcome
            obs = nxt
        self.steps += steps
        final = distances[-1] if distances else obs.metrics.get("distance", math.nan)
        return EpisodeResult(
            index=index,
            steps=steps,
            final_distance=float(final),
            mean_distance=float(np.mean(distances)) if distances else float(final),
            return_=float(total),
            outcome=outcome,
            explore_p=p_sum / steps if steps else 0.0,
            start=placement.label,
        )

    def run(
        self, episodes: int, on_episode: Callable[[EpisodeResult], None] | None = None
    ) -> list[EpisodeResult]:
        """Run ``episodes`` episodes; the motors are stopped on every way out."""
        results = []
        try:
            for i in range(episodes):
                results.append(self.episode(i))
                if on_episode is not None:
                    on_episode(results[-1])
        finally:
            try:
                self.driver.stop()
            except DriverError as e:
                log.error("%s: could not stop the motors: %s", self.driver.url, e)
        return results
