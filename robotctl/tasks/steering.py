"""The Khepera tasks' common part (seed 000, ch. 5): IR state, a steering action, an RF reward.

State: the eight IR proximity readings normalised to [0, 1] (10-bit units / 1023; index 0 is the
seed's s1, the left sensor; 5 the right one, 6 and 7 the rear). Action: one component in [-1, 1],
a deviation of ``action * max_turn_rad`` (positive: to the left), turned on the spot, followed by
a forward move of ``forward_m`` (stop-and-go: the env stops and senses afterwards). Reward: the
task's RF expression (:mod:`robotctl.reward.expression`) over the sensors ``ir`` and
``contact`` and their previous readings. Metrics per step: every estimator's value; the episodes
never end early (outcome "timeout" at ``steps_per_episode``). No camera.

``contact`` is one value, 1.0 when the last move touched something as the robot itself can tell,
else 0.0: a normalised IR reading at least :data:`CONTACT_LEVEL`, or a move that covered less
than :data:`BLOCKED_PROGRESS` of ``forward_m`` by the wheel encoders' odometry (a robot pushed
against a wall turns on the spot, then its forward move stalls or slides; a free move covers
19.7-20.0 mm of 20 in the simulator). Without odometry only the IR part counts.
"""

from __future__ import annotations

import math

import numpy as np

from drivers.base import Sensors
from robotctl.common.checks import (
    MAX_LENGTH_M,
    MAX_STEPS,
    count,
    finite,
    require,
    within,
)
from robotctl.errors import ConfigError, DriverError
from robotctl.reward.expression import RewardConfig, RewardFunction, compile_reward
from robotctl.tasks.base import Detections, Observation, Senses, Task
from robotctl.tasks.motion import Motion

IR_SENSORS = 8
IR_FULL_SCALE = 1023.0
CONTACT_LEVEL = 0.98
"""Normalised IR reading from which the robot counts itself in contact (the ring saturates at
about 5 mm)."""
BLOCKED_PROGRESS = 0.9
"""Share of ``forward_m`` below which a forward move counts as blocked, in (0, 1)."""
SENSORS = ("ir", "contact")
"""The readings an RF estimator of a steering task may use."""


def check_motion(config: object) -> None:
    """Range checks of the motion fields every steering task config has: steps_per_episode in
    [1, 10^6], forward_m and wheel_base_m in (0, 10] m, max_speed_mps in (0, 10] m/s."""
    c = config
    require("steps_per_episode", c.steps_per_episode, count(c.steps_per_episode, 1, MAX_STEPS),
            f"an integer in [1, {MAX_STEPS}]")
    require("max_turn_rad", c.max_turn_rad, finite(c.max_turn_rad) and 0 < c.max_turn_rad
            <= math.pi, "an angle in (0, pi] rad")
    require("forward_m", c.forward_m, within(c.forward_m, 0, MAX_LENGTH_M) and c.forward_m > 0,
            f"a distance in (0, {MAX_LENGTH_M:g}] m")
    require("speed", c.speed, 0 < c.speed <= 1, "a normalised wheel speed in (0, 1]")
    require("wheel_base_m", c.wheel_base_m,
            within(c.wheel_base_m, 0, MAX_LENGTH_M) and c.wheel_base_m > 0,
            f"a distance in (0, {MAX_LENGTH_M:g}] m")
    require("max_speed_mps", c.max_speed_mps, within(c.max_speed_mps, 0, 10) and
            c.max_speed_mps > 0, "a speed in (0, 10] m/s")


class SteeringTask(Task):
    """Steer, then move forward, rewarded by an RF over the IR ring; see the module docstring.

    ``config`` carries ``steps_per_episode``, ``max_turn_rad``, ``forward_m``, ``speed``
    (normalised wheel speed of both parts of the move), ``wheel_base_m``, ``max_speed_mps``
    (the robot's, to time the move) and ``reward`` (the RF).
    """

    state_dim = IR_SENSORS
    action_dim = 1
    state_bounds = (0.0, 1.0)
    uses_camera = False
    reflex_turn_rad = 0.0
    """The learning reflex's turn when nothing is in sight, rad (positive: to the left), before
    the usual forward move (:mod:`robotctl.loop.reflexes`)."""

    def __init__(self, config) -> None:
        self.config = config
        self.senses = Senses(sensors=("proximity", "odometry"))
        self.steps_per_episode = config.steps_per_episode
        for name, spec in config.reward.estimators.items():
            where = f"{self.name}.reward.estimators.{name}"
            if spec.sensor not in SENSORS:
                raise ConfigError(f"{where}.sensor: expected 'ir' or 'contact' (the task's "
                                  f"sensors), got {spec.sensor!r}")
            n = IR_SENSORS if spec.sensor == "ir" else 1
            if any(i >= n for i in spec.index):
                raise ConfigError(f"{where}.index: expected indices 0..{n - 1}, got "
                                  f"{list(spec.index)}")
            if spec.weights and len(spec.weights) != (len(spec.index) or n):
                raise ConfigError(f"{where}.weights: expected {len(spec.index) or n} "
                                  f"weights, got {len(spec.weights)}")
        self.rf: RewardFunction = compile_reward(config.reward)
        self._previous: dict[str, np.ndarray] | None = None
        self._odometry: tuple[float, float, float] | None = None

    @property
    def reward_config(self) -> RewardConfig:
        """The RF with its current parameters (as tuned so far)."""
        c = self.config.reward
        return RewardConfig(c.positive, c.negative, c.priority, c.estimators,
                            dict(self.rf.parameters))

    def reset(self) -> None:
        self._previous = None
        self._odometry = None

    def act(self, action: np.ndarray, motion: Motion) -> None:
        c = self.config
        turn = float(np.clip(action, -1.0, 1.0)[0]) * c.max_turn_rad
        v = c.speed * c.max_speed_mps
        if turn != 0.0:
            side = math.copysign(c.speed, turn)
            motion.drive(-side, side, abs(turn) * c.wheel_base_m / 2 / v)
        motion.drive(c.speed, c.speed, c.forward_m / v)

    def reflex_action(self) -> np.ndarray:
        """The action of :attr:`reflex_turn_rad`, shape (1,), in [-1, 1]."""
        return np.array([float(np.clip(self.reflex_turn_rad / self.config.max_turn_rad, -1, 1))])

    def undo(self, motion: Motion) -> None:
        """Drive the last forward move back (``forward_m`` in reverse; the turn stays)."""
        c = self.config
        motion.drive(-c.speed, -c.speed, c.forward_m / (c.speed * c.max_speed_mps))

    def observe(self, detections: Detections, sensors: Sensors | None) -> Observation:
        proximity = sensors.proximity if sensors is not None else ()
        if len(proximity) != IR_SENSORS:
            raise DriverError(f"task {self.name!r} needs {IR_SENSORS} IR proximity readings, "
                              f"the robot gave {len(proximity)} (a Khepera's ring)")
        ir = np.clip(np.asarray(proximity, dtype=float) / IR_FULL_SCALE, 0.0, 1.0)
        odometry = sensors.odometry if sensors is not None else None
        blocked = False
        if odometry is not None and self._odometry is not None:
            moved = math.hypot(odometry[0] - self._odometry[0], odometry[1] - self._odometry[1])
            blocked = moved < BLOCKED_PROGRESS * self.config.forward_m
        self._odometry = odometry
        touching = blocked or float(ir.max()) >= CONTACT_LEVEL
        readings = {"ir": ir, "contact": np.array([1.0 if touching else 0.0])}
        values = self.rf.values(readings, self._previous)
        self._previous = readings
        return Observation(ir, self.rf.reward_of(values), metrics=values)
