"""Tasks: what the robot learns. A task owns its state, reward, termination, starts and actions."""

from robotctl.tasks.base import Detections, Observation, Senses, Start, Task
from robotctl.tasks.centre import CentreConfig, CentreTask
from robotctl.tasks.corridor import CorridorConfig, CorridorTask

TASKS = ("centre", "corridor")

__all__ = [
    "TASKS", "CentreConfig", "CentreTask", "CorridorConfig", "CorridorTask", "Detections",
    "Observation", "Senses", "Start", "Task",
]
