"""Every robotctl task as a Gymnasium environment (the ``gym`` extra), for learners written
against Gymnasium (Stable-Baselines3, CleanRL, ...).

A thin wrapper over the :class:`~robotctl.loop.env.RobotEnv` that :func:`robotctl.runs.build.build`
makes from a run configuration, so the robot, camera, classifier, stop-and-go step and episode
starts are exactly those of ``robotctl sim`` (or of a real robot, given a driver URL). Importing
this module registers ``robotctl/<Task>-v0`` for every task, e.g.::

    import gymnasium
    import robotctl.gym  # noqa: F401  (registers the environments)

    env = gymnasium.make("robotctl/Centre-v0", seed=0)
    obs, info = env.reset(seed=0)  # reseeds the episode starts: episode 0 of seed 0 again
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

Spaces: observations ``Box(low, high, (task.state_dim,), float32)`` with the task's
``state_bounds``; actions ``Box(-1, 1, (task.action_dim,), float32)``, normalised wheel
commands. ``step`` refuses (``ValueError``) an action of another shape, NaN, infinite or outside
``[-1, 1]``, and raises ``gymnasium.error.ResetNeeded`` before the first ``reset`` and once an
episode has ended (``terminated`` or ``truncated``), until ``reset``: the robot never drives on
a finished episode. ``reset(seed=S)`` restarts the episode count of seed ``S``, so every learner
given one seed meets the same sequence of starts; ``reset()`` goes on to the next episode. The
env ends episodes itself (``truncated`` at the task's step limit). ``info`` is the env's without its
clock readings (``timings``, ``sensed_at``, ``time_s``), so that a seed replays exactly, and with
its ``episode`` index as ``episode_index``: Gymnasium's wrappers and SB3 keep ``episode`` for
their episode statistics.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
except ImportError as e:  # the optional extra
    raise ImportError("robotctl.gym needs the 'gym' extra: pip install -e '.[gym]'") from e

from robotctl.errors import ConfigError
from robotctl.runs.build import build
from robotctl.runs.config import RunConfig, load_config
from robotctl.tasks import TASKS


def env_id(task: str) -> str:
    """The registered id of ``task``, e.g. "robotctl/Centre-v0"."""
    return f"robotctl/{task.capitalize()}-v0"


class RobotctlEnv(gymnasium.Env):
    """One task as a ``gymnasium.Env``; see the module docstring.

    Args:
        task: one of :data:`robotctl.tasks.TASKS`.
        seed: seed of the episode starts and the simulator (until ``reset(seed=)``), >= 0.
        config: run configuration (default: the defaults); its ``[run]`` task and seed are
            replaced by the arguments, and its learner is not used.
        config_file: a TOML run configuration to read instead of ``config``.
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(
        self,
        task: str = "centre",
        *,
        seed: int = 0,
        config: RunConfig | None = None,
        config_file: str | Path | None = None,
    ) -> None:
        if config_file is not None:
            config = load_config(Path(config_file))
        config = config if config is not None else RunConfig()
        spec = dataclasses.replace(config.run, task=task, seed=seed, learner="random",
                                   eval_episodes=0)
        self._run = build(dataclasses.replace(config, run=spec),
                          source=str(config_file) if config_file else "defaults")
        self.env = self._run.env
        t = self.env.task
        low, high = t.state_bounds
        self.observation_space = spaces.Box(low, high, (t.state_dim,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (t.action_dim,), np.float32)
        self.render_mode = None
        self._ended = True  # no episode yet: step() needs reset() first

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        state, info = self.env.reset(seed=seed, options=options)
        self._ended = False
        return state.astype(np.float32), _gym_info(info)

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._ended:
            raise gymnasium.error.ResetNeeded(
                "step() with no episode running (before reset(), or after it terminated or "
                "was truncated): call reset() first")
        state, reward, terminated, truncated, info = self.env.step(self._checked(action))
        self._ended = bool(terminated or truncated)
        return state.astype(np.float32), float(reward), terminated, truncated, _gym_info(info)

    def _checked(self, action: Any) -> np.ndarray:
        """``action`` as a float64 array, or ConfigError (a ValueError) if it is not a finite
        array of the action space's shape within ``[-1, 1]``."""
        shape = self.action_space.shape
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            a = None
        if a is None or a.shape != shape or not np.all(np.isfinite(a)) or np.any(np.abs(a) > 1):
            raise ConfigError(f"action: expected a finite array of shape {shape} within "
                              f"[-1, 1], got {action!r}")
        return a

    def close(self) -> None:
        """Stop the robot and release the driver and camera."""
        self._run.close()


def _gym_info(info: dict[str, Any]) -> dict[str, Any]:
    out = {k: v for k, v in info.items()
           if k not in ("timings", "sensed_at", "time_s", "episode")}
    out["episode_index"] = info["episode"]
    return out


for _task in TASKS:
    if env_id(_task) not in gymnasium.registry:
        gymnasium.register(env_id(_task), entry_point=RobotctlEnv, kwargs={"task": _task})
