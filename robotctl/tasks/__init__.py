"""Tasks: what the robot learns. A task owns its state, reward, termination, starts and actions."""

from robotctl.tasks.base import Detections, Observation, Senses, Start, Task
from robotctl.tasks.centre import CentreConfig, CentreTask
from robotctl.tasks.corridor import CorridorConfig, CorridorTask
from robotctl.tasks.obstacle import ObstacleConfig, ObstacleTask
from robotctl.tasks.wall import WallConfig, WallTask

TASKS = ("centre", "corridor", "obstacle", "wall")
RF_TASKS = ("obstacle", "wall")  # the tasks whose reward is an RF expression (seed 000)

__all__ = [
    "RF_TASKS", "TASKS", "CentreConfig", "CentreTask", "CorridorConfig", "CorridorTask",
    "Detections", "ObstacleConfig", "ObstacleTask", "Observation", "Senses", "Start", "Task",
    "WallConfig", "WallTask",
]
