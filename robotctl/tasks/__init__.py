"""Tasks: what the robot learns. A task owns its state, reward, termination, starts and actions."""

from robotctl.tasks.base import Detections, Observation, Senses, Start, Task
from robotctl.tasks.centre import CentreConfig, CentreTask

TASKS = ("centre",)

__all__ = [
    "TASKS", "CentreConfig", "CentreTask", "Detections", "Observation", "Senses", "Start", "Task",
]
