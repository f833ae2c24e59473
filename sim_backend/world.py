"""A pymunk world: a walled arena and one differential-drive robot.

The robot is a dynamic circle pulled by a velocity motor: a kinematic control body moves at the
velocity the wheel speeds give, and a pivot and a gear joint with bounded force and torque (the
motors' strength) make the robot follow it (pymunk's top-down-friction recipe). In free space the
robot drives exactly like its kinematics; against a wall the bounded motor loses and the robot
stops. Time advances only through :meth:`World.advance`.
"""

from __future__ import annotations

import math

import pymunk

from sim_backend.robots import RobotSpec

_WALL_RADIUS_M = 0.02
_MOTOR_FORCE_N = 5.0  # far more than moving 0.27 kg needs, far less than a wall resists

Pose = tuple[float, float, float]
"""(x m, y m, heading rad CCW from world +x)."""


class World:
    """An ``width_m`` x ``height_m`` arena with walls on its border, origin at a corner.

    Args:
        robot: the robot's geometry.
        width_m, height_m: arena size, m.
        physics_dt_s: fixed physics time step, s (sub-steps of every ``advance``).
    """

    def __init__(
        self, robot: RobotSpec, *, width_m: float, height_m: float, physics_dt_s: float = 0.01
    ) -> None:
        self.robot = robot
        self.width_m, self.height_m = width_m, height_m
        self.physics_dt_s = physics_dt_s
        self.time_s = 0.0
        self.wheels = (0.0, 0.0)
        self.space = pymunk.Space()
        self.space.collision_slop = 0.0005  # m; pymunk's default (0.1) suits pixels, not metres
        corners = [(0, 0), (width_m, 0), (width_m, height_m), (0, height_m)]
        for a, b in zip(corners, corners[1:] + corners[:1], strict=True):
            wall = pymunk.Segment(self.space.static_body, a, b, _WALL_RADIUS_M)
            wall.friction = 0.0
            self.space.add(wall)
        moment = pymunk.moment_for_circle(robot.mass_kg, 0, robot.radius_m)
        self.body = pymunk.Body(robot.mass_kg, moment)
        shape = pymunk.Circle(self.body, robot.radius_m)
        shape.friction = 0.0
        self.control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        pivot = pymunk.PivotJoint(self.control, self.body, (0, 0), (0, 0))
        pivot.max_bias = 0.0  # match velocities only: a motor, not a spring to a position
        pivot.max_force = _MOTOR_FORCE_N
        gear = pymunk.GearJoint(self.control, self.body, 0.0, 1.0)
        gear.max_bias = 0.0
        gear.max_force = _MOTOR_FORCE_N * robot.wheel_base_m / 2
        self.space.add(self.body, shape, self.control, pivot, gear)
        self.place((width_m / 2, height_m / 2, 0.0))

    @property
    def pose(self) -> Pose:
        x, y = self.body.position
        return (float(x), float(y), float(self.body.angle))

    def place(self, pose: Pose) -> None:
        """Put the robot at ``pose`` at rest (the reset an experimenter does by hand)."""
        x, y, heading = pose
        r = self.robot.radius_m
        if not (r <= x <= self.width_m - r and r <= y <= self.height_m - r):
            raise ValueError(f"pose {pose} puts the robot outside the arena")
        self.body.position = (x, y)
        self.body.angle = heading
        self.body.velocity = (0.0, 0.0)
        self.body.angular_velocity = 0.0
        self.control.position, self.control.angle = (x, y), heading
        self.control.velocity, self.control.angular_velocity = (0.0, 0.0), 0.0
        self.space.reindex_shapes_for_body(self.body)

    def advance(self, seconds: float) -> None:
        """Integrate the world for ``seconds`` (whole physics steps) at the current wheels."""
        steps = max(0, round(seconds / self.physics_dt_s))
        v, w = self.robot.twist(*self.wheels)
        for _ in range(steps):
            a = self.body.angle
            self.control.velocity = (v * math.cos(a), v * math.sin(a))
            self.control.angular_velocity = w
            self.space.step(self.physics_dt_s)
        self.time_s += steps * self.physics_dt_s
