"""Tuning RF parameters so that exploration meets rewards and penalties in chosen proportions
(seed 000, sec. 3.4-3.5).

Target: under exploration, a fraction ``p_plus`` of steps is rewarded (+1) and ``p_minus``
penalised (-1), the rest ``p0 = 1 - p_plus - p_minus`` null.

* **Analytic** (linear case): when an estimator composed with the sensors is linear and the
  situations are uniformly distributed, the number of rewards in ``N`` exploration steps is
  linear in the parameter, ``#r = m theta + b``, so ``theta = (N p - b) / m``
  (:func:`analytic_threshold`); :func:`uniform_line` gives ``m, b`` for a constraint
  ``g < theta`` or ``g > theta`` on an estimator uniform over ``[low, high]``.
* **UPA** (:class:`UPA`, non-linear but monotonic): one iteration per exploratory step; windowed
  observers ``n+ = #(+1 in the last window steps) / window`` (and ``n-``); the step of a
  parameter shrinks by ``shrink`` each time its observer crosses its target; each parameter moves
  by its step against the observer's error, in the direction its list's proportion grows with it
  (:meth:`~robotctl.reward.expression.RewardFunction.direction`); it stops once the proportions
  are within ``eps`` of their targets for ``patience`` consecutive iterations. The stop rule
  counts over the last ``check_window`` steps (500), not over the observers' 25: with independent
  situations a 25-step proportion has a standard deviation of 0.09 around p = 0.3, so the seed's
  rule (within 0.05 for 50 consecutive iterations) would almost never be met.
* **Dynamic-UPA**: the same updates during learning (``stop=False``), targets the proportions
  wanted at the end; :attr:`UPA.trajectory` records theta and the observers per iteration.

:func:`make_upa` sets a UPA over an RF's tunable pair (:func:`tuned_parameters`) and
:func:`analytic_parameters` applies the analytic method to an RF; driving a robot to feed them is
:mod:`robotctl.loop.rf_tuning`'s.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from robotctl.common.checks import finite, require
from robotctl.errors import ConfigError
from robotctl.reward.expression import RewardFunction


def uniform_line(low: float, high: float, direction: int, steps: int) -> tuple[float, float]:
    """``(m, b)`` with ``#r = m theta + b`` over ``steps`` situations for an estimator uniform
    over ``[low, high]``: ``direction`` +1 for ``g < theta`` (``#r = steps (theta - low) / w``),
    -1 for ``g > theta`` (``#r = steps (high - theta) / w``), ``w = high - low``."""
    if not (finite(low) and finite(high) and high > low):
        raise ConfigError(f"uniform_line: expected low < high, got {low}, {high}")
    if direction not in (1, -1):
        raise ConfigError(f"uniform_line: direction must be +1 or -1, got {direction}")
    m = direction * steps / (high - low)
    return m, -m * (low if direction == 1 else high)


def analytic_threshold(m: float, b: float, p: float, steps: int) -> float:
    """The seed's eq. for the linear case: ``theta = (steps p - b) / m`` (``#r = m theta + b``)."""
    if m == 0 or not finite(m):
        raise ConfigError(f"analytic: the count does not depend on the parameter (m = {m})")
    return (steps * p - b) / m


@dataclass(frozen=True)
class UPAConfig:
    """UPA's constants (defaults: the seed's Khepera obstacle-avoidance run).

    Attributes:
        p_plus, p_minus: target proportions of rewards and penalties, each in [0, 1], sum <= 1.
        step: initial parameter step ``dtheta``, estimator units, > 0.
        shrink: ``k1 = k2``, factor applied to a step when its observer crosses its target,
            in (0, 1).
        window: ``dt``, exploration steps the observers count over, >= 1.
        check_window: steps the stop rule's proportions count over, >= 1 (see the module
            docstring: a 25-step window is too noisy to be within 0.05 for long).
        eps: tolerance on ``|n - p|`` for the stop rule, > 0.
        patience: ``k``, consecutive iterations within ``eps`` before UPA stops, >= 1.
        max_iterations: UPA gives up (not converged) after this many, >= 1.
        dynamic: run Dynamic-UPA during learning (``robotctl sim``, TOML table ``[upa]``),
            towards ``p_plus`` and ``p_minus`` as the proportions wanted at the end.
    """

    p_plus: float = 0.3
    p_minus: float = 0.3
    step: float = 0.02
    shrink: float = 0.9
    window: int = 25
    check_window: int = 500
    eps: float = 0.05
    patience: int = 50
    max_iterations: int = 2000
    dynamic: bool = False

    def __post_init__(self) -> None:
        require("p_plus", self.p_plus, 0 <= self.p_plus <= 1, "a proportion in [0, 1]")
        require("p_minus", self.p_minus, 0 <= self.p_minus <= 1 - self.p_plus,
                "a proportion in [0, 1 - p_plus]")
        require("step", self.step, finite(self.step) and self.step > 0, "a number > 0")
        require("shrink", self.shrink, 0 < self.shrink < 1, "a factor in (0, 1)")
        require("window", self.window, self.window >= 1, "an integer >= 1")
        require("check_window", self.check_window, self.check_window >= 1, "an integer >= 1")
        require("eps", self.eps, finite(self.eps) and self.eps > 0, "a number > 0")
        require("patience", self.patience, self.patience >= 1, "an integer >= 1")
        require("max_iterations", self.max_iterations, self.max_iterations >= 1,
                "an integer >= 1")


@dataclass(frozen=True)
class UPAState:
    """One UPA iteration: the parameters after it and the observers that drove it."""

    iteration: int
    theta_plus: float
    theta_minus: float
    observed_plus: float
    observed_minus: float


def _proportions(rewards: deque[float]) -> tuple[float, float]:
    if not rewards:
        return math.nan, math.nan
    n = len(rewards)
    return sum(r > 0 for r in rewards) / n, sum(r < 0 for r in rewards) / n


def _sign(x: float) -> int:
    return (x > 0) - (x < 0)


def _clamp(x: float, bounds: tuple[float, float]) -> float:
    return min(max(x, bounds[0]), bounds[1])


class UPA:
    """The Update Parameters Algorithm (seed fig. 3.6); Dynamic-UPA with ``stop=False``.

    Args:
        config: targets and constants.
        theta_plus, theta_minus: initial parameters of the lists c+ and c-.
        direction_plus, direction_minus: +1 when the list's proportion grows with its
            parameter (``g < theta``), -1 when it falls (``g > theta``).
        stop: stop after ``patience`` iterations within ``eps`` (UPA) or never (Dynamic-UPA).
        range_plus, range_minus: ``(low, high)`` each parameter is kept in, the range of the
            estimator it is compared with (:meth:`~robotctl.reward.expression.RewardFunction.
            range`): beyond it a constraint is always or never true, and a parameter that had
            walked past it would take many steps to come back.

    Feed it every exploratory step's reward with :meth:`update`; read ``theta_plus`` and
    ``theta_minus`` after each.
    """

    def __init__(self, config: UPAConfig, *, theta_plus: float, theta_minus: float,
                 direction_plus: int, direction_minus: int, stop: bool = True,
                 range_plus: tuple[float, float] = (-math.inf, math.inf),
                 range_minus: tuple[float, float] = (-math.inf, math.inf)) -> None:
        if direction_plus not in (1, -1) or direction_minus not in (1, -1):
            raise ConfigError("UPA: directions must be +1 or -1")
        self.config, self.stop = config, stop
        self.theta_plus, self.theta_minus = float(theta_plus), float(theta_minus)
        self.direction_plus, self.direction_minus = direction_plus, direction_minus
        self.range_plus, self.range_minus = range_plus, range_minus
        self.step_plus = self.step_minus = config.step
        self._window: deque[float] = deque(maxlen=config.window)
        self._check: deque[float] = deque(maxlen=config.check_window)
        # the sign of each observer's last nonzero error: a crossing is a change of it, also
        # one through the target itself (a window can hold exactly p * window rewards)
        self._sides = (0, 0)
        self.within = 0  # consecutive iterations within eps
        self.iterations = 0
        self.converged = False
        self.trajectory: list[UPAState] = []

    def state(self) -> dict:
        """Everything :meth:`restore` needs to go on exactly from here, as JSON data (the
        trajectory included, a row ``[iteration, theta+, theta-, n+, n-]`` per iteration)."""
        return {"theta_plus": self.theta_plus, "theta_minus": self.theta_minus,
                "step_plus": self.step_plus, "step_minus": self.step_minus,
                "window": list(self._window), "check": list(self._check),
                "sides": list(self._sides), "within": self.within,
                "iterations": self.iterations, "converged": self.converged,
                "trajectory": [[s.iteration, s.theta_plus, s.theta_minus, s.observed_plus,
                                s.observed_minus] for s in self.trajectory]}

    def restore(self, state: dict) -> None:
        """Continue from a :meth:`state` of a UPA with the same config; KeyError, TypeError or
        ValueError if ``state`` is not one."""
        self.theta_plus, self.theta_minus = float(state["theta_plus"]), \
            float(state["theta_minus"])
        self.step_plus, self.step_minus = float(state["step_plus"]), float(state["step_minus"])
        self._window = deque(map(float, state["window"]), maxlen=self.config.window)
        self._check = deque(map(float, state["check"]), maxlen=self.config.check_window)
        side_plus, side_minus = map(int, state["sides"])
        self._sides = (side_plus, side_minus)
        self.within, self.iterations = int(state["within"]), int(state["iterations"])
        self.converged = bool(state["converged"])
        self.trajectory = [UPAState(int(i), float(tp), float(tm), float(op), float(om))
                           for i, tp, tm, op, om in state["trajectory"]]

    @property
    def done(self) -> bool:
        """UPA has stopped: converged, or out of iterations (never for Dynamic-UPA)."""
        return self.stop and (self.converged or self.iterations >= self.config.max_iterations)

    def observers(self) -> tuple[float, float]:
        """``(n+, n-)``: the proportions of +1 and -1 over the window (so far, before it fills)."""
        return _proportions(self._window)

    def checked(self) -> tuple[float, float]:
        """The proportions of +1 and -1 over the last ``check_window`` steps (the stop rule's)."""
        return _proportions(self._check)

    def update(self, reward: float) -> None:
        """One iteration (steps 1-5) after an exploratory step that received ``reward``."""
        if self.done:
            return
        cfg = self.config
        reward = float(reward)
        self._window.append(reward)
        self._check.append(reward)
        n_plus, n_minus = self.observers()
        e_plus, e_minus = n_plus - cfg.p_plus, n_minus - cfg.p_minus
        # step 2: an observer that crossed its target since it was last off it shrinks its step
        side_plus, side_minus = _sign(e_plus) or self._sides[0], _sign(e_minus) or self._sides[1]
        if side_plus * self._sides[0] < 0:
            self.step_plus *= cfg.shrink
        if side_minus * self._sides[1] < 0:
            self.step_minus *= cfg.shrink
        self._sides = (side_plus, side_minus)  # step 4
        # step 3: too many rewards -> move theta+ the way that gives fewer (and so for theta-)
        self.theta_plus = _clamp(self.theta_plus - self.direction_plus * _sign(e_plus)
                                 * self.step_plus, self.range_plus)
        self.theta_minus = _clamp(self.theta_minus - self.direction_minus * _sign(e_minus)
                                  * self.step_minus, self.range_minus)
        self.iterations += 1
        c_plus, c_minus = self.checked()
        if (len(self._check) == cfg.check_window and abs(c_plus - cfg.p_plus) < cfg.eps
                and abs(c_minus - cfg.p_minus) < cfg.eps):
            self.within += 1
        else:
            self.within = 0
        self.converged = self.within >= cfg.patience  # step 5
        self.trajectory.append(UPAState(self.iterations, self.theta_plus, self.theta_minus,
                                        n_plus, n_minus))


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


def analytic_parameters(rf: RewardFunction, p_plus: float, p_minus: float) -> dict[str, float]:
    """theta+ and theta- by the analytic method, for an RF whose lists are each one constraint
    on a *linear* estimator: one sensor component ``s`` in [0, 1] (normalised readings) times
    its weight, no difference. Under its hypothesis (situations uniform, so ``g`` uniform over
    its range) the proportion is linear in theta (:func:`uniform_line`).

    Raises ConfigError for any other RF (use UPA).
    """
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
