"""A pymunk world: a walled arena and one differential-drive robot.

The robot is a dynamic circle (or its outline's polygon, about the wheel axle) pulled by a
velocity motor: a kinematic control body moves at the velocity the wheel speeds give, and a pivot
and a gear joint with bounded force and torque (the motors' strength) make the robot follow it
(pymunk's top-down-friction recipe). In free space the robot drives exactly like its kinematics;
against a wall the bounded motor loses and the robot stops.

Obstacles are static circles and wall segments besides the border. Every time the robot's body
starts touching a wall or an obstacle counts one collision (:attr:`World.collisions`). The wheels'
travel (m, left and right, from the body's motion) is integrated per physics step
(:attr:`World.wheel_travel_m`): what wheel encoders count.

Time advances only in whole physics steps (:meth:`World.step`, :meth:`World.advance`) and is counted
as an integer (:attr:`World.ticks`): ``time_s`` is ``ticks * physics_dt_s``, never a running float
sum, so a long run does not drift and equal step counts give equal times.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pymunk

from sim_backend.robots import RobotSpec

_WALL_RADIUS_M = 0.02
_MOTOR_FORCE_N = 5.0  # far more than moving 0.27 kg needs, far less than a wall resists
_ROBOT_TYPE = 1  # pymunk collision type of the robot's body
ROBOT_FILTER = pymunk.ShapeFilter(group=1)
"""Shape filter that leaves the robot's own body out of a query (its sensors see past it)."""

Circle = tuple[tuple[float, float], float]
"""A round obstacle: ((x m, y m), radius m)."""

Pose = tuple[float, float, float]
"""(x m, y m, heading rad CCW from world +x)."""
Wall = tuple[tuple[float, float], tuple[float, float]]
"""A straight wall from one end to the other, (x m, y m) each (thickness: the border's)."""


class World:
    """An ``width_m`` x ``height_m`` arena with walls on its border, origin at a corner.

    Args:
        robot: the robot's geometry.
        width_m, height_m: arena size, m.
        physics_dt_s: fixed physics time step, s (sub-steps of every ``advance``).
        walls: further static walls inside the arena (corridors, a wall course's bays).
        circles: round obstacles.
        wall_radius_m: half the thickness of the border and the walls, m.
    """

    def __init__(
        self,
        robot: RobotSpec,
        *,
        width_m: float,
        height_m: float,
        physics_dt_s: float = 0.01,
        walls: Sequence[Wall] = (),
        circles: Sequence[Circle] = (),
        wall_radius_m: float = _WALL_RADIUS_M,
    ) -> None:
        self.robot = robot
        self.width_m, self.height_m = width_m, height_m
        if not (math.isfinite(physics_dt_s) and physics_dt_s > 0):
            raise ValueError(f"physics_dt_s must be a positive time step, s, got {physics_dt_s}")
        self.physics_dt_s = physics_dt_s
        self.ticks = 0  # physics steps integrated since the world was made
        self.wheels = (0.0, 0.0)
        self.collisions = 0  # times the robot started touching a wall or an obstacle
        self.wheel_travel_m = [0.0, 0.0]  # (left, right) distance the wheels rolled, m
        self.space = pymunk.Space()
        self.space.collision_slop = 0.0005  # m; pymunk's default (0.1) suits pixels, not metres
        corners = [(0, 0), (width_m, 0), (width_m, height_m), (0, height_m)]
        border = list(zip(corners, corners[1:] + corners[:1], strict=True))
        static = [pymunk.Segment(self.space.static_body, a, b, wall_radius_m)
                  for a, b in [*border, *walls]]
        static += [pymunk.Circle(self.space.static_body, r, c) for c, r in circles]
        for shape in static:
            shape.friction = 0.0
            self.space.add(shape)
        self.segments = np.array([[*a, *b] for a, b in [*border, *walls]], dtype=float)
        """Every static wall as a row (x0, y0, x1, y1), m (what a range finder sees; it does
        not see ``circles``)."""
        if robot.outline_m:
            moment = pymunk.moment_for_poly(robot.mass_kg, robot.outline_m)
            self.body = pymunk.Body(robot.mass_kg, moment)
            shape: pymunk.Shape = pymunk.Poly(self.body, robot.outline_m)
        else:
            moment = pymunk.moment_for_circle(robot.mass_kg, 0, robot.radius_m)
            self.body = pymunk.Body(robot.mass_kg, moment)
            shape = pymunk.Circle(self.body, robot.radius_m)
        shape.friction = 0.0
        shape.collision_type = _ROBOT_TYPE
        shape.filter = ROBOT_FILTER
        self.robot_shape = shape
        self.space.on_collision(_ROBOT_TYPE, 0, begin=self._bumped)
        self.control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        pivot = pymunk.PivotJoint(self.control, self.body, (0, 0), (0, 0))
        pivot.max_bias = 0.0  # match velocities only: a motor, not a spring to a position
        pivot.max_force = _MOTOR_FORCE_N
        gear = pymunk.GearJoint(self.control, self.body, 0.0, 1.0)
        gear.max_bias = 0.0
        gear.max_force = _MOTOR_FORCE_N * robot.wheel_base_m / 2
        self.space.add(self.body, shape, self.control, pivot, gear)
        self.place((width_m / 2, height_m / 2, 0.0))

    def _bumped(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        self.collisions += 1

    def is_free(self, x: float, y: float, margin_m: float) -> bool:
        """The robot at (x, y) would be at least ``margin_m`` from every wall and obstacle,
        whatever its heading (a robot with an outline: its bounding circle)."""
        r = self.robot.radius_m
        if not (r + margin_m <= x <= self.width_m - r - margin_m
                and r + margin_m <= y <= self.height_m - r - margin_m):
            return False
        hit = self.space.point_query_nearest((x, y), r + margin_m, ROBOT_FILTER)
        return hit is None

    @property
    def time_s(self) -> float:
        """Simulated time, s: ``ticks * physics_dt_s``."""
        return self.ticks * self.physics_dt_s

    @property
    def pose(self) -> Pose:
        x, y = self.body.position
        return (float(x), float(y), float(self.body.angle))

    def place(self, pose: Pose) -> None:
        """Put the robot at ``pose`` at rest (the reset an experimenter does by hand)."""
        x, y, heading = pose
        c, s = math.cos(heading), math.sin(heading)
        r = self.robot.radius_m
        corners = [(x + c * px - s * py, y + s * px + c * py) for px, py in self.robot.outline_m]
        if not corners:
            corners = [(x - r, y - r), (x + r, y + r)]
        if not all(0 <= cx <= self.width_m and 0 <= cy <= self.height_m for cx, cy in corners):
            raise ValueError(f"pose {pose} puts the robot outside the arena")
        self.body.position = (x, y)
        self.body.angle = heading
        self.body.velocity = (0.0, 0.0)
        self.body.angular_velocity = 0.0
        self.control.position, self.control.angle = (x, y), heading
        self.control.velocity, self.control.angular_velocity = (0.0, 0.0), 0.0
        self.space.reindex_shapes_for_body(self.body)

    def advance(self, seconds: float) -> int:
        """Integrate for the whole number of physics steps nearest ``seconds``; returns it.

        For time that must add up over many calls, use :class:`sim_backend.clock.SimClock`.
        """
        steps = max(0, round(seconds / self.physics_dt_s))
        self.step(steps)
        return steps

    def step(self, steps: int) -> None:
        """Integrate ``steps`` physics steps at the current wheels."""
        if steps < 0:
            raise ValueError(f"steps must be >= 0, got {steps}")
        v, w = self.robot.twist(*self.wheels)
        for _ in range(steps):
            a = self.body.angle
            self.control.velocity = (v * math.cos(a), v * math.sin(a))
            self.control.angular_velocity = w
            self.space.step(self.physics_dt_s)
            self.ticks += 1
            (vx, vy), a = self.body.velocity, self.body.angle
            forward = (vx * math.cos(a) + vy * math.sin(a)) * self.physics_dt_s
            turn = self.body.angular_velocity * self.robot.wheel_base_m / 2 * self.physics_dt_s
            self.wheel_travel_m[0] += forward - turn
            self.wheel_travel_m[1] += forward + turn
