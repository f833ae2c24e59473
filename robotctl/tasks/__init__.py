"""Tasks: what the robot learns. A task owns its state, reward, termination and reset."""

from robotctl.tasks.base import Observation, Placement, Task
from robotctl.tasks.centre import CentreConfig, CentreTask

TASKS = ("centre",)

__all__ = ["TASKS", "CentreConfig", "CentreTask", "Observation", "Placement", "Task"]
