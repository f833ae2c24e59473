"""RF parameter files: what ``robotctl tune-rf --json FILE`` writes and ``robotctl sim
--rf-params FILE`` reads.

The file is a JSON object with ``"task"`` (the task whose RF it tunes) and ``"parameters"``
(name -> value); tune-rf's other keys (observers, iterations, ...) are ignored here.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

from robotctl.errors import ConfigError
from robotctl.runs.config import RunConfig

RF_TASKS = ("obstacle", "wall")
"""Tasks whose reward is an RF expression (the centre task's is minus a distance: no RF)."""


def read_rf_params(path: Path) -> tuple[str, dict[str, float]]:
    """``(task, parameters)`` from a parameter file; ConfigError naming the file and the key."""
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ConfigError(f"--rf-params {path}: no such file") from None
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise ConfigError(f"--rf-params {path}: not a JSON file: {e}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"--rf-params {path}: expected a JSON object")
    task, params = data.get("task"), data.get("parameters")
    if task not in RF_TASKS:
        raise ConfigError(f"--rf-params {path}: task: expected one of {', '.join(RF_TASKS)}, "
                          f"got {task!r}")
    if not isinstance(params, dict) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in params.values()):
        raise ConfigError(f"--rf-params {path}: parameters: expected an object of names to "
                          f"finite numbers, got {params!r}")
    return task, {k: float(v) for k, v in params.items()}


def with_rf_params(config: RunConfig, path: Path) -> RunConfig:
    """``config`` with its task's RF parameters replaced by the file's."""
    task, params = read_rf_params(path)
    if task != config.run.task:
        raise ConfigError(f"--rf-params {path}: tunes the {task} task's RF, the run's task is "
                          f"{config.run.task}")
    table = getattr(config, task)
    known = table.reward.parameters
    unknown = [k for k in params if k not in known]
    if unknown:
        raise ConfigError(f"--rf-params {path}: parameters.{unknown[0]}: not a parameter of the "
                          f"{task} RF ({', '.join(known)})")
    reward = dataclasses.replace(table.reward, parameters={**known, **params})
    return dataclasses.replace(config, **{task: dataclasses.replace(table, reward=reward)})
