"""Seeds 001/002's task: follow a corridor route to a goal, one completed move per step.

State: the discrete-event state code of :mod:`robotctl.supervised.deds` (default the seeds' 10 bits)
as a 1-vector. Actions: four discrete moves, carried out to completion (stop-and-go): Stop (wheels
still for ``stop_s``), Forward (``forward_m`` by odometry), Right and Left (turn until the
odometry heading reaches the next multiple of 45 degrees, so turning errors do not add up).
An action is a 1-vector in [-1, 1] like every task's: code ``k`` of 4 is the centre of the
k-th quarter, ``-1 + (2k + 1) / 4`` (:mod:`robotctl.supervised.actions`).

Scale: the seeds' Pioneer 2-AT moved 500 mm with thresholds of 1.0 m and 1.45 m and a 3 m goal
region; ``scale`` (default 0.2, a Thymio: 100 mm moves, 0.2 m and 0.29 m thresholds, 0.6 m goal
region) multiplies every length of the move and of the state layout.

A masked action (Forward with the front blocked, ...) is never carried out: the task stops
instead and counts it in the ``masked`` metric (the explorer never chooses one; this guards
everything else that steps the env).

Reward (the seeds' dense preset): ``+goal_reward`` on reaching a goal state; ``-(n_max *
step_time_s)`` on a fail state (nothing but Stop allowed); otherwise ``-(n * step_time_s)`` for
the episode's n-th step (n from 1), also on the step that hits the step limit (n_max), which is
not terminal (the learner bootstraps there). A supervised 20-step route earns 2000 - 1.75 * (1 +
... + 19) = 1667.5.

The goal scan is the range scan at the goal pose: ``goal_scan`` (a JSON list of ranges, m) or,
in the simulator, taken there by :meth:`CorridorTask.capture_goal` before the run.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drivers.base import Driver, Sensors, Simulation
from robotctl.common.checks import (
    MAX_DURATION_S,
    MAX_LENGTH_M,
    MAX_STEPS,
    count,
    finite,
    require,
    within,
)
from robotctl.errors import ConfigError
from robotctl.supervised.actions import action_code
from robotctl.supervised.deds import Deds, DedsSpec
from robotctl.tasks.base import Detections, Observation, Senses, Start, Task
from robotctl.tasks.motion import Motion

TURN_RAD = math.pi / 4


def seeds_reward(step: int, outcome: str, *, n_max: int, step_time_s: float,
                 goal_reward: float) -> float:
    """The seeds' dense reward for the ``step``-th step (from 1) ending with ``outcome``
    ("goal", "fail" or "")."""
    if outcome == "goal":
        return goal_reward
    if outcome == "fail":
        return -n_max * step_time_s
    return -step * step_time_s


@dataclass(frozen=True)
class CorridorConfig:
    """Parameters of the corridor task (TOML ``[corridor]``; lengths at the seeds' scale, m).

    Attributes:
        scale: robot scale against the seeds' Pioneer, in (0, 10] (0.2: a Thymio).
        forward_m: a Forward move before scaling, m, in (0, 10] (the seeds' 0.5).
        forward_speed: normalised wheel speed of a Forward, in (0, 1].
        turn_speed: normalised wheel speed of a turn, in (0, 1] (0.19: ~45 deg/s on a Thymio).
        stop_s: how long a Stop holds the wheels still, s, in (0, 3600].
        poll_s: odometry read period while a move runs, s, in (0, 3600].
        move_timeout_s: longest a move may take, s, in (0, 3600] (a robot pinned by a wall
            times out).
        steps_per_episode: step limit n_max, in [1, 10^6].
        step_time_s: T_step of the reward, s, in (0, 3600].
        goal_reward: reward on reaching the goal, > 0.
        start_pose: the episodes' start (x m, y m, heading rad), odometry frame, not scaled.
        goal_pose: the goal (x m, y m, heading rad), odometry frame, not scaled.
        goal_scan: JSON file with the stored goal scan (a list of ranges, m); "" takes it in the
            simulator at ``goal_pose``.
        state: the state layout, masks and terminal conditions (default: the seeds').
    """

    scale: float = 0.2
    forward_m: float = 0.5
    forward_speed: float = 0.5
    turn_speed: float = 0.19
    stop_s: float = 2.0
    poll_s: float = 0.05
    move_timeout_s: float = 20.0
    steps_per_episode: int = 256
    step_time_s: float = 1.75
    goal_reward: float = 2000.0
    # the simulated course, sim_backend.corridor.CORRIDOR_START and CORRIDOR_GOAL
    start_pose: tuple[float, float, float] = (0.5, 3.2, 0.0)
    goal_pose: tuple[float, float, float] = (1.2, 2.3, 0.0)
    goal_scan: str = ""
    state: DedsSpec = field(default_factory=DedsSpec)

    def __post_init__(self) -> None:
        for name, high, unit in (("scale", 10.0, ""), ("forward_m", MAX_LENGTH_M, " m"),
                                 ("stop_s", MAX_DURATION_S, " s"),
                                 ("poll_s", MAX_DURATION_S, " s"),
                                 ("move_timeout_s", MAX_DURATION_S, " s"),
                                 ("step_time_s", MAX_DURATION_S, " s")):
            value = getattr(self, name)
            require(name, value, within(value, 0, high) and value > 0,
                    f"a number in (0, {high:g}]{unit}")
        require("goal_reward", self.goal_reward, finite(self.goal_reward)
                and self.goal_reward > 0, "a number > 0")
        for name in ("forward_speed", "turn_speed"):
            value = getattr(self, name)
            require(name, value, finite(value) and 0 < value <= 1, "a wheel speed in (0, 1]")
        require("steps_per_episode", self.steps_per_episode,
                count(self.steps_per_episode, 1, MAX_STEPS), f"an integer in [1, {MAX_STEPS}]")


class CorridorTask(Task):
    """The corridor route of seeds 001/002; see the module docstring."""

    name = "corridor"
    state_dim = 1
    action_dim = 1
    senses = Senses(sensors=("odometry", "range_scan"))

    def __init__(self, config: CorridorConfig) -> None:
        self.config = config
        self.deds = Deds(config.state).scaled(config.scale)
        self.state_bounds = (0.0, float(self.deds.n_states))
        self.steps_per_episode = config.steps_per_episode
        self.forward_m = config.forward_m * config.scale
        self.goal_scan: tuple[float, ...] | None = (
            _read_scan(Path(config.goal_scan)) if config.goal_scan else None)
        self._state = 0
        self._previous = 0
        self._steps = 0
        self._t0: float | None = None
        self._masked = 0

    def capture_goal(self, driver: Driver, simulation: Simulation) -> None:
        """Store the scan at ``goal_pose``: the simulator places the robot there and reads."""
        simulation.place(self.config.goal_pose, seed=0)
        self.goal_scan = driver.read().range_scan

    def start(self, rng: np.random.Generator) -> Start:
        x, y, heading = self.config.start_pose
        return Start(label=f"corridor start ({x:.2f}, {y:.2f})", heading_rad=heading,
                     pose=self.config.start_pose)

    def reset(self) -> None:
        self._previous, self._steps, self._t0, self._masked = 0, 0, None, 0

    def act(self, action: np.ndarray, motion: Motion) -> None:
        code = action_code(action)
        self._steps += 1
        if not self.deds.allowed(self._state)[code]:
            self._masked += 1
            code = 0
        self._previous = code
        cfg = self.config
        if code == 0:
            motion.drive(0.0, 0.0, cfg.stop_s)
        elif code == 1:
            x0, y0, _ = _odometry(motion.driver.read())
            motion.drive_until(
                cfg.forward_speed, cfg.forward_speed,
                lambda r: math.hypot(_odometry(r)[0] - x0, _odometry(r)[1] - y0)
                >= self.forward_m,
                timeout_s=cfg.move_timeout_s, poll_s=cfg.poll_s)
        else:
            sign = -1.0 if code == 2 else 1.0  # right is clockwise
            heading0 = _odometry(motion.driver.read())[2]
            target = (round(heading0 / TURN_RAD) + sign) * TURN_RAD
            motion.drive_until(
                -sign * cfg.turn_speed, sign * cfg.turn_speed,
                lambda r: sign * _angle(_odometry(r)[2] - target) >= 0,
                timeout_s=cfg.move_timeout_s, poll_s=cfg.poll_s)

    def observe(self, detections: Detections, sensors: Sensors | None) -> Observation:
        pose = _odometry(sensors)
        if not sensors.range_scan:
            raise ConfigError("the corridor task needs a range scanner: the reading has no "
                              "range_scan")
        cfg = self.config
        code = self.deds.observe(scan=sensors.range_scan, pose=pose,
                                 previous_action=self._previous,
                                 goal_xy=cfg.goal_pose[:2], goal_scan=self.goal_scan)
        self._state = code
        if self._t0 is None:
            self._t0 = sensors.time_s
        outcome = "goal" if self.deds.is_goal(code) else "fail" if self.deds.is_fail(code) else ""
        reward = seeds_reward(self._steps, outcome, n_max=cfg.steps_per_episode,
                              step_time_s=cfg.step_time_s, goal_reward=cfg.goal_reward)
        metrics = {"distance": math.hypot(pose[0] - cfg.goal_pose[0], pose[1] - cfg.goal_pose[1]),
                   # to the microsecond: a difference of two clock readings carries the
                   # rounding of their size, and equal episodes must report equal times
                   "elapsed_s": round(sensors.time_s - self._t0, 6),
                   "masked": float(self._masked)}
        return Observation(np.array([float(code)]), reward, bool(outcome), outcome, metrics)


def _odometry(sensors: Sensors) -> tuple[float, float, float]:
    if sensors.odometry is None:
        raise ConfigError("the corridor task needs odometry: the reading has none")
    return sensors.odometry


def _angle(rad: float) -> float:
    """``rad`` wrapped to (-pi, pi]."""
    return math.pi - (math.pi - rad) % (2 * math.pi)


def _read_scan(path: Path) -> tuple[float, ...]:
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"corridor.goal_scan: {path}: no such file") from None
    except (OSError, ValueError) as e:
        raise ConfigError(f"corridor.goal_scan: {path}: not a JSON list of ranges ({e})") from e
    if not isinstance(data, list) or not data or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and v >= 0 for v in data):
        raise ConfigError(f"corridor.goal_scan: {path}: expected a JSON list of ranges >= 0 m")
    return tuple(float(v) for v in data)
