"""Tuning an RF on a robot: random exploration through a :class:`~robotctl.loop.env.RobotEnv`.

:func:`tune_upa` drives uniformly random actions (the seed's exploration phase, before learning),
feeds every step's reward to :class:`~robotctl.reward.tuning.UPA` and writes the new parameters
into the task's RF before the next step. :func:`measure` drives random actions with the
parameters fixed and counts the proportions of rewards and penalties. Episodes follow one another
as the task defines them (starts, resets); actions come from the run's ``explore`` streams.
Every step ends with the motors stopped (the env's rule); the caller closes the env.
"""

from __future__ import annotations

import numpy as np

from robotctl.common import seeding
from robotctl.loop.env import RobotEnv
from robotctl.reward.expression import RewardFunction
from robotctl.reward.tuning import UPA, Proportions, UPAConfig, make_upa


class _RandomSteps:
    """Uniformly random actions through ``env``, episode after episode."""

    def __init__(self, env: RobotEnv, seed: int, first_episode: int = 0) -> None:
        self.env, self.seed, self.episode = env, seed, first_episode - 1
        self.rng: np.random.Generator | None = None
        self._new_episode()

    def _new_episode(self) -> None:
        self.episode += 1
        self.rng = seeding.generator(self.seed, "explore", self.episode)
        _, info = self.env.reset(options={"episode": self.episode})
        self.ended = bool(info["terminal"])

    def step(self) -> float:
        """One random action; its reward."""
        if self.ended:
            self._new_episode()
        action = self.rng.uniform(-1.0, 1.0, self.env.task.action_dim)
        _, reward, terminated, truncated, _ = self.env.step(action)
        self.ended = terminated or truncated
        return reward


def _collisions(env: RobotEnv) -> int | None:
    sim = env.driver.simulation
    return getattr(sim, "collisions", None) if sim is not None else None


def tune_upa(env: RobotEnv, rf: RewardFunction, config: UPAConfig, *, seed: int,
             stop: bool = True) -> UPA:
    """Run UPA on ``env`` (whose task rewards with ``rf``) until it stops; returns it (its
    ``theta_plus``/``theta_minus`` are also set in ``rf``)."""
    task = env.task
    upa, plus, minus = make_upa(rf, config, sensor_range=task.state_bounds,
                                components=task.state_dim, stop=stop)
    steps = _RandomSteps(env, seed)
    while not upa.done:
        upa.update(steps.step())
        rf.set(**{plus: upa.theta_plus, minus: upa.theta_minus})
    return upa


def measure(env: RobotEnv, *, steps: int, seed: int, first_episode: int = 0) -> Proportions:
    """Proportions of rewards and penalties over ``steps`` random steps with the RF as it is."""
    walker = _RandomSteps(env, seed, first_episode)
    before = _collisions(env)
    rewards = np.array([walker.step() for _ in range(steps)])
    after = _collisions(env)
    return Proportions(float((rewards > 0).mean()), float((rewards < 0).mean()), steps,
                       None if before is None else after - before)
