"""Reinforcement-function (RF) expressions: constraints on sensor estimators (seed 000, sec. 3).

An RF is written in a task's ``reward`` table::

    [obstacle.reward]
    positive = "drho < theta_plus"              # the list c+
    negative = "rho > theta_minus"              # the list c-
    priority = "positive"                       # which list wins when both hold

    [obstacle.reward.estimators]
    rho = { sensor = "ir", weights = [1, 1, 1, 1, 1, 1, 2, 2] }
    drho = { sensor = "ir", weights = [1, 1, 1, 1, 1, 1, 2, 2], difference = true }

    [obstacle.reward.parameters]
    theta_plus = 0.2
    theta_minus = 1.8

and evaluates to ``prior(c+, c-)`` (+1 or -1) when c+ or c- holds, else 0. A list is built from
constraints ``estimator op parameter`` (``op`` one of ``< <= > >= =``; the right-hand side a
parameter name or a number) joined by ``and``, ``or``, ``not`` and parentheses (``not`` binds
tightest, then ``and``, then ``or``); an empty list is false.

Estimators (:class:`EstimatorSpec`) read one named sensor vector the task provides (``ir``: the
eight Khepera proximity readings normalised to [0, 1], index 0 = the seed's s1) and compute, over
the components ``index`` (all when empty) with weights ``p_i`` (ones when empty):
integral ``sum p_i s_i``, minimum ``min p_i s_i`` or maximum ``max p_i s_i``; with
``difference`` the change of that value since the previous reading (per control step, 0 on an
episode's first step: there is no previous reading), with ``absolute`` its magnitude.

:func:`compile_reward` parses once into a :class:`RewardFunction` whose :meth:`~RewardFunction.
reward` does no parsing; its parameters can be changed in place (the tuners do).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from robotctl.common.checks import finite, require
from robotctl.errors import ConfigError

KINDS = ("integral", "minimum", "maximum")
OPERATORS = ("<", "<=", ">", ">=", "=")
PRIORITIES = ("positive", "negative")
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


@dataclass(frozen=True)
class EstimatorSpec:
    """A state-variable estimator ``g`` over one named sensor vector.

    Attributes:
        sensor: name of the reading the task provides, e.g. "ir".
        kind: "integral" (weighted sum), "minimum" or "maximum" of ``p_i s_i``.
        index: components used, 0-based; empty: all of them.
        weights: ``p_i`` per used component; empty: all 1.
        difference: the value's change since the previous reading (velocity estimator).
        absolute: the magnitude of the value (after ``difference``).
    """

    sensor: str
    kind: str = "integral"
    index: tuple[int, ...] = ()
    weights: tuple[float, ...] = ()
    difference: bool = False
    absolute: bool = False

    def __post_init__(self) -> None:
        require("sensor", self.sensor, bool(_NAME.match(self.sensor)), "a sensor name")
        require("kind", self.kind, self.kind in KINDS, f"one of {', '.join(KINDS)}")
        require("index", self.index, all(i >= 0 for i in self.index), "indices >= 0")
        require("weights", self.weights, all(finite(w) for w in self.weights) and (
            not self.weights or not self.index or len(self.weights) == len(self.index)),
            "finite numbers, one per index")


@dataclass(frozen=True)
class RewardConfig:
    """An RF expression (TOML table ``[<task>.reward]``); see the module docstring.

    Attributes:
        positive: the list c+ (rewarded when true), "" for false.
        negative: the list c- (penalised when true), "" for false.
        priority: "positive" (+1 when both hold, the seed's rule) or "negative".
        estimators: estimator name -> spec.
        parameters: parameter name -> value (theta), in the estimators' units.
    """

    positive: str = ""
    negative: str = ""
    priority: str = "positive"
    estimators: dict[str, EstimatorSpec] = field(default_factory=dict)
    parameters: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        require("positive", self.positive, bool(self.positive.strip() or self.negative.strip()),
                "a constraint list in positive or negative (a reward table replaces the "
                "task's RF; change only its parameters with --rf-params)")
        require("priority", self.priority, self.priority in PRIORITIES,
                f"one of {', '.join(PRIORITIES)}")
        for name, value in self.parameters.items():
            require(f"parameters.{name}", value, finite(value), "a finite number")
        for name in (*self.estimators, *self.parameters):
            require(name, name, bool(_NAME.match(name)) and name not in _KEYWORDS,
                    "a name of letters, digits and _ (not and/or/not)")
        compile_reward(self)  # every expression error surfaces here, at load time


# -- parsing -----------------------------------------------------------------------------------
_KEYWORDS = ("and", "or", "not")
_TOKEN = re.compile(r"\s*(?:(<=|>=|==|<|>|=)|(\()|(\))|([A-Za-z_][A-Za-z0-9_]*)|"
                    r"([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?))")


@dataclass(frozen=True)
class Constraint:
    """``estimator op rhs``: ``rhs`` a parameter name, or None with ``constant`` its value."""

    estimator: str
    op: str
    parameter: str | None
    constant: float = math.nan


@dataclass(frozen=True)
class Node:
    """A boolean node: "and", "or" (``args``), "not" (one arg) or "leaf" (``constraint``)."""

    kind: str
    args: tuple[Node, ...] = ()
    constraint: Constraint | None = None


def _tokens(text: str, key: str) -> list[tuple[str, str, int]]:
    """(kind, text, column) tokens; kind in op ( ) name number."""
    out, pos = [], 0
    while pos < len(text):
        if text[pos:].strip() == "":
            break
        m = _TOKEN.match(text, pos)
        if m is None:
            col = pos + len(text[pos:]) - len(text[pos:].lstrip()) + 1
            raise ConfigError(f"{key}: column {col}: unexpected {text[col - 1:col + 9]!r}, "
                              "expected a name, a number, an operator or a parenthesis")
        kind = ("op", "(", ")", "name", "number")[m.lastindex - 1]
        out.append((kind, m.group(m.lastindex), m.start(m.lastindex) + 1))
        pos = m.end()
    return out


class _Parser:
    """Recursive descent: or-expr := and-expr ('or' and-expr)*; and-expr := unary ('and'
    unary)*; unary := 'not' unary | '(' or-expr ')' | name op (name | number)."""

    def __init__(self, text: str, key: str, config: RewardConfig) -> None:
        self.tokens, self.key, self.config, self.i = _tokens(text, key), key, config, 0
        self.end = len(text) + 1

    def fail(self, expected: str) -> None:
        if self.i < len(self.tokens):
            _, got, col = self.tokens[self.i]
            raise ConfigError(f"{self.key}: column {col}: expected {expected}, got {got!r}")
        raise ConfigError(f"{self.key}: column {self.end}: expected {expected}, got the end")

    def peek(self) -> tuple[str, str, int] | None:
        return self.tokens[self.i] if self.i < len(self.tokens) else None

    def take_word(self, word: str) -> bool:
        t = self.peek()
        if t is not None and t[0] == "name" and t[1] == word:
            self.i += 1
            return True
        return False

    def parse(self) -> Node:
        node = self.or_expr()
        if self.peek() is not None:
            self.fail("'and', 'or' or the end")
        return node

    def or_expr(self) -> Node:
        args = [self.and_expr()]
        while self.take_word("or"):
            args.append(self.and_expr())
        return args[0] if len(args) == 1 else Node("or", tuple(args))

    def and_expr(self) -> Node:
        args = [self.unary()]
        while self.take_word("and"):
            args.append(self.unary())
        return args[0] if len(args) == 1 else Node("and", tuple(args))

    def unary(self) -> Node:
        if self.take_word("not"):
            return Node("not", (self.unary(),))
        t = self.peek()
        if t is not None and t[0] == "(":
            self.i += 1
            node = self.or_expr()
            if self.peek() is None or self.peek()[0] != ")":
                self.fail("')'")
            self.i += 1
            return node
        if t is None or t[0] != "name" or t[1] in _KEYWORDS:
            self.fail(f"an estimator ({', '.join(self.config.estimators) or 'none defined'}), "
                      "'not' or '('")
        if t[1] not in self.config.estimators:
            self.fail(f"an estimator of reward.estimators "
                      f"({', '.join(self.config.estimators) or 'none defined'})")
        self.i += 1
        op = self.peek()
        if op is None or op[0] != "op":
            self.fail(f"an operator ({' '.join(OPERATORS)})")
        self.i += 1
        rhs = self.peek()
        if rhs is not None and rhs[0] == "number":
            self.i += 1
            return Node("leaf", constraint=Constraint(t[1], _op(op[1]), None, float(rhs[1])))
        if rhs is None or rhs[0] != "name" or rhs[1] not in self.config.parameters:
            self.fail(f"a number or a parameter of reward.parameters "
                      f"({', '.join(self.config.parameters) or 'none defined'})")
        self.i += 1
        return Node("leaf", constraint=Constraint(t[1], _op(op[1]), rhs[1]))


def _op(text: str) -> str:
    return "=" if text == "==" else text


def parse(text: str, key: str, config: RewardConfig) -> Node | None:
    """The tree of one constraint list (None for an empty one); ``key`` names it in errors."""
    if not text.strip():
        return None
    return _Parser(text, key, config).parse()


# -- evaluation --------------------------------------------------------------------------------
Readings = Mapping[str, np.ndarray]
"""Sensor name -> vector of the current (or previous) reading, as the task provides them."""


class Estimator:
    """A compiled :class:`EstimatorSpec`; ``value(current, previous)``."""

    def __init__(self, name: str, spec: EstimatorSpec) -> None:
        self.name, self.spec = name, spec
        self.index = np.asarray(spec.index, dtype=np.intp) if spec.index else None
        self.weights = np.asarray(spec.weights, dtype=float) if spec.weights else None
        self.reduce = {"integral": np.sum, "minimum": np.min, "maximum": np.max}[spec.kind]

    def position(self, readings: Readings) -> float:
        """``g`` of one reading: the weighted sum, minimum or maximum of ``p_i s_i``."""
        s = readings.get(self.spec.sensor)
        if s is None:
            raise ConfigError(f"reward.estimators.{self.name}: no sensor {self.spec.sensor!r} "
                              f"in this task (it provides {', '.join(readings)})")
        s = np.asarray(s, dtype=float)
        if self.index is not None:
            if self.index.max() >= len(s):
                raise ConfigError(f"reward.estimators.{self.name}: index {int(self.index.max())}"
                                  f" out of range: {self.spec.sensor!r} has {len(s)} components")
            s = s[self.index]
        if self.weights is not None:
            if len(self.weights) != len(s):
                raise ConfigError(f"reward.estimators.{self.name}: {len(self.weights)} weights"
                                  f" for {len(s)} components of {self.spec.sensor!r}")
            s = self.weights * s
        return float(self.reduce(s))

    def range(self, low: float, high: float, components: int) -> tuple[float, float]:
        """The values the estimator can take when each of the sensor's ``components`` lies in
        ``[low, high]``."""
        n = len(self.spec.index) or components
        w = self.weights if self.weights is not None else np.ones(n)
        lows, highs = np.minimum(w * low, w * high), np.maximum(w * low, w * high)
        if self.spec.kind == "integral":
            g_low, g_high = float(lows.sum()), float(highs.sum())
        elif self.spec.kind == "maximum":
            g_low, g_high = float(lows.max()), float(highs.max())
        else:
            g_low, g_high = float(lows.min()), float(highs.min())
        if self.spec.difference:
            g_low, g_high = g_low - g_high, g_high - g_low
        if self.spec.absolute:
            g_low, g_high = max(0.0, g_low), max(abs(g_low), abs(g_high))
        return g_low, g_high

    def value(self, current: Readings, previous: Readings | None) -> float:
        """The estimator on the current reading (its change since ``previous`` with
        ``difference``: 0 without a previous reading)."""
        v = self.position(current)
        if self.spec.difference:
            v = v - self.position(previous) if previous is not None else 0.0
        return abs(v) if self.spec.absolute else v


_COMPARE: dict[str, Callable[[float, float], bool]] = {
    "<": lambda a, b: a < b, "<=": lambda a, b: a <= b, ">": lambda a, b: a > b,
    ">=": lambda a, b: a >= b, "=": lambda a, b: a == b,
}


class RewardFunction:
    """A compiled RF: ``reward(current, previous) -> +1, -1 or 0``.

    Attributes:
        config: the expression it was compiled from (with its parameters at compile time).
        parameters: current parameter values, name -> value; tuners change them in place.
    """

    def __init__(self, config: RewardConfig) -> None:
        self.config = config
        self.parameters: dict[str, float] = dict(config.parameters)
        self.estimators = {n: Estimator(n, s) for n, s in config.estimators.items()}
        self.positive = parse(config.positive, "positive", config)
        self.negative = parse(config.negative, "negative", config)
        self._plus = self._compile(self.positive)
        self._minus = self._compile(self.negative)

    def _compile(self, node: Node | None) -> Callable[[dict[str, float]], bool]:
        """A closure over the estimator values; parameters are looked up at call time."""
        if node is None:
            return lambda values: False
        if node.kind == "leaf":
            c, compare, params = node.constraint, _COMPARE[node.constraint.op], self.parameters
            if c.parameter is None:
                return lambda values: compare(values[c.estimator], c.constant)
            return lambda values: compare(values[c.estimator], params[c.parameter])
        args = [self._compile(a) for a in node.args]
        if node.kind == "not":
            return lambda values: not args[0](values)
        if node.kind == "and":
            return lambda values: all(a(values) for a in args)
        return lambda values: any(a(values) for a in args)

    def values(self, current: Readings, previous: Readings | None = None) -> dict[str, float]:
        """Every estimator's value for the current and previous readings."""
        return {n: e.value(current, previous) for n, e in self.estimators.items()}

    def lists(self, values: dict[str, float]) -> tuple[bool, bool]:
        """(c+, c-) for estimator values."""
        return self._plus(values), self._minus(values)

    def reward(self, current: Readings, previous: Readings | None = None) -> float:
        """``prior(c+, c-)`` when either list holds, else 0."""
        return self.reward_of(self.values(current, previous))

    def reward_of(self, values: dict[str, float]) -> float:
        """The reward for estimator values (:meth:`values`)."""
        plus, minus = self.lists(values)
        if plus and minus:
            return 1.0 if self.config.priority == "positive" else -1.0
        return 1.0 if plus else -1.0 if minus else 0.0

    def set(self, **values: float) -> None:
        """Change parameters in place (every name must exist)."""
        for name, value in values.items():
            if name not in self.parameters:
                raise ConfigError(f"reward.parameters: no parameter {name!r} (known: "
                                  f"{', '.join(self.parameters)})")
            self.parameters[name] = float(value)

    def direction(self, parameter: str) -> int:
        """How the probability that the list holding ``parameter`` is true changes as the
        parameter grows: +1 (``g < theta``: more rewards), -1 (``g > theta``).

        Raises ConfigError when it is not monotonic: the parameter is compared with ``=``, or
        appears with both directions or in both lists.
        """
        found: list[tuple[str, int]] = []
        for where, node in (("positive", self.positive), ("negative", self.negative)):
            _directions(node, parameter, 1, where, found)
        if not found:
            raise ConfigError(f"reward.parameters.{parameter}: used in no constraint")
        if len({d for _, d in found}) != 1 or len({w for w, _ in found}) != 1 or 0 in {
                d for _, d in found}:
            raise ConfigError(f"reward.parameters.{parameter}: the proportion of its list is "
                              "not monotonic in it (compared with '=', or in both directions "
                              "or both lists): tune it by hand")
        return found[0][1]

    def range(self, parameter: str, low: float, high: float,
              components: int) -> tuple[float, float]:
        """The values of the estimators ``parameter`` is compared with (the smallest to the
        largest), when each of a sensor's ``components`` lies in ``[low, high]``: beyond them
        its constraint is always or never true."""
        ranges = [self.estimators[c.estimator].range(low, high, components)
                  for c in _constraints(self.positive) + _constraints(self.negative)
                  if c.parameter == parameter]
        if not ranges:
            raise ConfigError(f"reward.parameters.{parameter}: used in no constraint")
        return min(r[0] for r in ranges), max(r[1] for r in ranges)

    def list_of(self, parameter: str) -> str:
        """"positive" or "negative": the list ``parameter`` is compared in."""
        self.direction(parameter)
        found: list[tuple[str, int]] = []
        for where, node in (("positive", self.positive), ("negative", self.negative)):
            _directions(node, parameter, 1, where, found)
        return found[0][0]


def _constraints(node: Node | None) -> list[Constraint]:
    if node is None:
        return []
    if node.kind == "leaf":
        return [node.constraint]
    return [c for a in node.args for c in _constraints(a)]


def _directions(node: Node | None, parameter: str, sign: int, where: str,
                found: list[tuple[str, int]]) -> None:
    if node is None:
        return
    if node.kind == "leaf":
        c = node.constraint
        if c.parameter == parameter:
            base = {"<": 1, "<=": 1, ">": -1, ">=": -1, "=": 0}[c.op]
            found.append((where, sign * base))
        return
    for a in node.args:
        _directions(a, parameter, -sign if node.kind == "not" else sign, where, found)


def compile_reward(config: RewardConfig) -> RewardFunction:
    """Parse ``config``'s lists once into a :class:`RewardFunction` (ConfigError naming the key,
    the column and what was expected)."""
    return RewardFunction(config)
