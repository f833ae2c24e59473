"""Tuning an RF on a robot: random exploration through a :class:`~robotctl.env.RobotEnv`.

:func:`tune_upa` drives uniformly random actions (the seed's exploration phase, before learning),
feeds every step's reward to :class:`~robotctl.reward.tuning.UPA` and writes the new parameters
into the task's RF before the next step. :func:`measure` drives random actions with the
parameters fixed and counts the proportions of rewards and penalties. Episodes follow one another
as the task defines them (starts, resets); actions come from the run's ``explore`` streams.
Every step ends with the motors stopped (the env's rule); the caller closes the env.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robotctl import seeding
from robotctl.env import RobotEnv
from robotctl.errors import ConfigError
from robotctl.reward.expression import RewardFunction
from robotctl.reward.tuning import UPA, UPAConfig


@dataclass(frozen=True)
class Proportions:
    """Rewards and penalties counted over ``steps`` random steps (and the bumps a simulator
    counted meanwhile, or None)."""

    plus: float
    minus: float
    steps: int
    collisions: int | None = None


def tuned_parameters(rf: RewardFunction) -> tuple[str, str]:
    """The names of theta+ (the one parameter of c+) and theta- (of c-).

    Raises ConfigError unless each list has exactly one parameter, monotonic in it.
    """
    names = {"positive": [], "negative": []}
    for name in rf.parameters:
        try:
            names[rf.list_of(name)].append(name)
        except ConfigError:
            continue  # unused or not monotonic: not tunable, left as it is
    for where, found in names.items():
        if len(found) != 1:
            raise ConfigError(f"reward.{where}: tuning needs exactly one monotonic parameter in "
                              f"the list, found {len(found)} ({', '.join(found) or 'none'})")
    return names["positive"][0], names["negative"][0]


def make_upa(rf: RewardFunction, config: UPAConfig, *, sensor_range: tuple[float, float],
             components: int, stop: bool = True) -> tuple[UPA, str, str]:
    """A UPA over ``rf``'s theta+ and theta- (:func:`tuned_parameters`, also returned), from
    their current values, each kept in its estimator's range for a sensor of ``components``
    readings in ``sensor_range``."""
    plus, minus = tuned_parameters(rf)
    upa = UPA(config, theta_plus=rf.parameters[plus], theta_minus=rf.parameters[minus],
              direction_plus=rf.direction(plus), direction_minus=rf.direction(minus), stop=stop,
              range_plus=rf.range(plus, *sensor_range, components),
              range_minus=rf.range(minus, *sensor_range, components))
    return upa, plus, minus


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


def analytic_parameters(rf: RewardFunction, p_plus: float, p_minus: float) -> dict[str, float]:
    """theta+ and theta- by the analytic method, for an RF whose lists are each one constraint
    on a *linear* estimator: one sensor component ``s`` in [0, 1] (normalised readings) times
    its weight, no difference. Under its hypothesis (situations uniform, so ``g`` uniform over
    its range) the proportion is linear in theta (:func:`~robotctl.reward.tuning.uniform_line`).

    Raises ConfigError for any other RF (use UPA).
    """
    from robotctl.reward.tuning import analytic_threshold, uniform_line

    out = {}
    for name, p, node in zip(tuned_parameters(rf), (p_plus, p_minus), (rf.positive, rf.negative),
                             strict=True):
        while node.kind == "not":
            node = node.args[0]
        spec = rf.estimators[node.constraint.estimator].spec if node.kind == "leaf" else None
        if spec is None or len(spec.index) != 1 or spec.difference or spec.absolute:
            raise ConfigError(f"reward.parameters.{name}: the analytic method needs its list to "
                              "be one constraint on one sensor component (a linear estimator, "
                              "no difference): use --method upa")
        w = spec.weights[0] if spec.weights else 1.0
        steps = 1000  # the counts' scale cancels out
        out[name] = analytic_threshold(
            *uniform_line(min(0.0, w), max(0.0, w), rf.direction(name), steps), p, steps)
    return out
