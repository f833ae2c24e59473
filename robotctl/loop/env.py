"""RobotEnv: one robot in one task, stepped one action at a time (Gymnasium's convention).

``reset(*, seed=None, options=None) -> (obs, info)`` and ``step(action) -> (obs, reward,
terminated, truncated, info)``, without importing gymnasium. The env owns the driver, the optional
camera and classifier, the task and the clock. One step:

1. the task carries out the action through a :class:`~robotctl.tasks.motion.Motion`;
2. the env stops the motors and waits ``settle_time_s`` -- **always, and only here**, so the
   state the learner sees is the result of the action just taken (the seed's fix for the delayed
   state), whatever the task did and however it failed;
3. the env senses what the task declared (a frame through the classifier, a sensor read) and the
   task turns that into the observation and reward.

Episode ``k`` starts where ``task.start`` says, drawn from that episode's own random stream
(:mod:`robotctl.common.seeding`); a :class:`Resetter` gets the robot there: the simulator places it,
a person is asked on a real robot (never from inside a step).

``info`` holds the task's metrics (e.g. ``distance``), ``outcome`` ("" until the episode ends),
``episode``, ``detections`` (the classifier's centroids, {} without a camera), and ``timings``:
seconds spent in ``act`` (action, stop and settle), ``capture``, ``classify``, ``read`` and
``observe``; ``sensed_at`` is the ``time.monotonic()`` of the sensing and ``time_s`` the env
clock's time then (simulated time in the simulator). :attr:`RobotEnv.last_frame` is the latest
frame sensed (a reference; no camera here writes a frame after capturing it).
"""

from __future__ import annotations

import logging
import math
import sys
import time
from dataclasses import dataclass
from typing import Any, Protocol, TextIO

import numpy as np

from drivers.base import Camera, Driver, Frame, Simulation
from drivers.clock import Clock
from robotctl.common import seeding
from robotctl.common.checks import (
    MAX_DURATION_S,
    require,
    within,
)
from robotctl.errors import ConfigError, DriverError
from robotctl.tasks.base import Observation, Start, Task
from robotctl.tasks.motion import Motion
from robotctl.vision import ColourClassifier

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LoopConfig:
    """Timing of one step (TOML table ``[loop]``).

    Attributes:
        action_time_s: how long a timed action is driven before the wheels stop, s, in
            (0, 3600].
        settle_time_s: pause after stopping before sensing, s, in [0, 3600] (0 in simulation).
    """

    action_time_s: float = 0.5
    settle_time_s: float = 0.0

    def __post_init__(self) -> None:
        require("action_time_s", self.action_time_s,
                within(self.action_time_s, 0, MAX_DURATION_S) and self.action_time_s > 0,
                f"a duration in (0, {MAX_DURATION_S:g}] s")
        require("settle_time_s", self.settle_time_s,
                within(self.settle_time_s, 0, MAX_DURATION_S),
                f"a duration in [0, {MAX_DURATION_S:g}] s")


class Resetter(Protocol):
    """Gets the robot to an episode's start before the env senses it."""

    def reset(self, start: Start, *, episode: int, seed: int) -> None:
        """Bring the robot to ``start`` for episode ``episode`` (``seed``: its noise stream)."""
        ...


class SimResetter:
    """Places the simulated robot at the start (and reseeds its sensor noise)."""

    def __init__(self, simulation: Simulation) -> None:
        self.simulation = simulation

    def reset(self, start: Start, *, episode: int, seed: int) -> None:
        if start.pose is not None:
            pose = start.pose
        elif start.free_xy is not None:
            pose = self.simulation.free_pose(start.free_xy, start.heading_rad)
        elif start.marked is not None:
            pose = self.simulation.scenario_pose(start.marked)
        elif start.landmark is not None and start.landmark_xy is not None:
            pose = self.simulation.pose_for_view(
                start.landmark, start.landmark_xy, start.heading_rad
            )
        else:
            raise ConfigError(f"start {start.label!r} gives neither a pose nor a landmark view")
        self.simulation.place(pose, seed=seed)


def describe(start: Start) -> str:
    """One line telling a person where to put the robot."""
    if start.pose is not None:
        x, y, heading = start.pose
        return f"{start.label}: x {x:.2f} m, y {y:.2f} m, heading {math.degrees(heading):.0f} deg"
    if start.free_xy is not None:
        u, v = start.free_xy
        return (f"{start.label}: anywhere free near ({u:.2f}, {v:.2f}) of the arena, heading "
                f"{math.degrees(start.heading_rad):.0f} deg")
    if start.marked is not None:
        return f"{start.label}: on start mark {start.marked}"
    if start.landmark_xy is not None:
        u, v = start.landmark_xy
        return (f"on the start mark, {start.label}, with the {start.landmark} landmark at "
                f"({u:.2f}, {v:.2f}) of the image")
    return start.label


class PromptResetter:
    """Asks a person at a terminal to put the robot at the start and press Enter."""

    def __init__(self, stdin: TextIO | None = None, stdout: TextIO | None = None) -> None:
        self.stdin = stdin if stdin is not None else sys.stdin
        self.stdout = stdout if stdout is not None else sys.stdout

    def reset(self, start: Start, *, episode: int, seed: int) -> None:
        self.stdout.write(
            f"episode {episode + 1}: put the robot {describe(start)}, then press Enter "
        )
        self.stdout.flush()
        if not self.stdin.readline():
            raise ConfigError("no answer at the reset prompt (standard input closed)")


class RobotEnv:
    """One robot in one task; see the module docstring.

    Args:
        driver: the robot link (closed by :meth:`close`).
        task: states, rewards, starts and how actions are carried out.
        clock: the driver's time (the simulator's own clock, or the wall clock).
        resetter: how the robot gets to each episode's start.
        camera: frames for the classifier; required when the task senses colours.
        classifier: colour LUT; required with a camera.
        config: step timing (settle time).
        seed: seed of the episode starts and the simulator's noise (``reset(seed=)`` changes it).
    """

    def __init__(
        self,
        *,
        driver: Driver,
        task: Task,
        clock: Clock,
        resetter: Resetter,
        camera: Camera | None = None,
        classifier: ColourClassifier | None = None,
        config: LoopConfig = LoopConfig(),
        seed: int = 0,
    ) -> None:
        colours = task.senses.colours
        if colours and (camera is None or classifier is None):
            raise ConfigError(f"task {task.name!r} senses {', '.join(colours)}: it needs a camera "
                              "and a colour classifier")
        if classifier is not None:
            unknown = [c for c in colours if c not in classifier.names]
            if unknown:
                raise ConfigError(f"colour {unknown[0]!r}: the classifier knows only "
                                  f"{', '.join(classifier.names)}")
        self.driver, self.task, self.clock, self.resetter = driver, task, clock, resetter
        self.camera, self.classifier, self.config = camera, classifier, config
        self.motion = Motion(driver, clock)
        self.seed = seed
        self.episode = -1  # index of the current episode
        self.steps = 0  # steps taken in the current episode
        self._next_episode = 0
        self._sensed_clock = 0.0
        self._detections: dict[str, tuple[float, float] | None] = {}
        self.last_frame: Frame | None = None  # the latest frame sensed (for robotctl view)

    # -- Gymnasium's calling convention ---------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; returns the first observation's state and info.

        Args:
            seed: new seed of the episode starts; episodes are counted from 0 again.
            options: ``{"episode": k}`` starts episode ``k`` (a resumed run continues there);
                ``"evaluation": True`` draws its start and noise from the evaluation stream
                instead of the training episodes' (:mod:`robotctl.common.seeding`).

        ``info["terminal"]`` is true when the start is already terminal (e.g. the landmark is out
        of view): step no further.
        """
        if seed is not None:
            self.seed, self._next_episode = seed, 0
        if options and "episode" in options:
            self._next_episode = int(options["episode"])
        self.episode, self._next_episode = self._next_episode, self._next_episode + 1
        if options and options.get("evaluation"):
            starts = seeding.generator(self.seed, "evaluation", 0, self.episode)
            noise = seeding.integer(self.seed, "evaluation", 1, self.episode)
        else:
            starts = seeding.generator(self.seed, "starts", self.episode)
            noise = seeding.integer(self.seed, "noise", self.episode)
        start = self.task.start(starts)
        self.driver.stop()
        self.resetter.reset(start, episode=self.episode, seed=noise)
        self.task.reset()
        self.steps = 0
        obs, timings, sensed_at = self._sense()
        info = self._info(obs, timings, sensed_at)
        info.update(start=start.label, terminal=obs.terminal)
        return obs.state, info

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Carry out ``action``, stop, settle, sense; see the module docstring."""
        if self.episode < 0:
            raise ConfigError("step() before reset()")
        t0 = time.perf_counter()
        try:
            self.task.act(np.asarray(action, dtype=float), self.motion)
        finally:
            self._halt()
        acted = time.perf_counter() - t0
        obs, timings, sensed_at = self._sense()
        self.steps += 1
        truncated = not obs.terminal and self.steps >= self.task.steps_per_episode
        info = self._info(obs, {"act": acted, **timings}, sensed_at)
        return obs.state, obs.reward, obs.terminal, truncated, info

    def undo(self) -> np.ndarray:
        """Undo the last action's forward move (the task's ``undo``), stop, settle and sense
        again; returns the new state. Not a step: nothing is counted or rewarded (the learning
        reflex of :mod:`robotctl.loop.reflexes`)."""
        try:
            self.task.undo(self.motion)
        finally:
            self._halt()
        obs, _, _ = self._sense()
        return obs.state

    def close(self) -> None:
        """Stop the robot and release the driver and camera; safe to call twice."""
        try:
            self.driver.close()
        finally:
            if self.camera is not None:
                self.camera.close()

    def __enter__(self) -> RobotEnv:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- inside -----------------------------------------------------------------------------
    def _halt(self) -> None:
        """Stop, then settle: the only place a step's motion ends."""
        try:
            self.driver.stop()
        except DriverError as e:
            log.error("could not stop the motors: %s", e)  # e names the link
            raise
        if self.config.settle_time_s > 0:
            self.clock.sleep(self.config.settle_time_s)

    def _sense(self) -> tuple[Observation, dict[str, float], float]:
        senses = self.task.senses
        timings: dict[str, float] = {}
        detections: dict[str, tuple[float, float] | None] = {}
        sensed_at, self._sensed_clock = time.monotonic(), self.clock.now()
        t = time.perf_counter()
        if senses.colours:
            frame = self.last_frame = self.camera.capture()
            t1 = time.perf_counter()
            detections = self.classifier.centroids(frame)
            t2 = time.perf_counter()
            timings.update(capture=t1 - t, classify=t2 - t1)
            t = t2
        sensors = None
        if senses.sensors:
            sensors = self.driver.read()
            t1 = time.perf_counter()
            timings["read"] = t1 - t
            t = t1
        obs = self.task.observe(detections, sensors)
        self._detections = detections
        timings["observe"] = time.perf_counter() - t
        return obs, timings, sensed_at

    def _info(self, obs: Observation, timings: dict[str, float], sensed_at: float) -> dict:
        return {**obs.metrics, "outcome": obs.outcome, "episode": self.episode,
                "detections": self._detections,
                "timings": timings, "sensed_at": sensed_at, "time_s": self._sensed_clock}
