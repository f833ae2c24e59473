"""Discrete-event states (seeds 001/002): a bit field of named predicates, and action masks.

One event is one completed action; after it the robot's situation is summarised as a few
booleans and small integers packed into one integer, the state code. A :class:`DedsSpec` (TOML
``[corridor.state]``) declares the fields, most significant first, each a predicate of one kind:

============== ==== ===========================================================================
kind           bits value
============== ==== ===========================================================================
scan_match     1    the range scan matches the stored goal scan: more than ``fraction`` of the
                    readings lie within ``tolerance_m`` of the stored reading at the same angle
previous_action 2   the action that led here (0 Stop, 1 Forward, 2 Right, 3 Left)
sector_clear   1    no range reading between ``from_deg`` and ``to_deg`` is below
                    ``threshold_m``: the reading itself (``measure = "range"``) or its forward
                    (robot x) component (``measure = "forward"``)
heading        3    odometry heading in 8 bins of 45 degrees, coded as :data:`HEADINGS`
goal_region    1    odometry x and y each within ``half_size_m`` of the goal position
============== ==== ===========================================================================

Scan angles: reading ``i`` of ``N`` over 180 degrees looks at ``(i + 0.5) * 180 / N`` degrees
counter-clockwise from the robot's right (0 right, 90 ahead, 180 left). Headings are
counter-clockwise from world +x, which is East.

The defaults are the seeds' 10-bit layout (b9 scan match, b8-b7 previous action, b6 right,
b5 front, b4 left clear, b3-b1 heading, b0 goal region) at the seeds' Pioneer scale (lengths
for a robot moving 0.5 m per Forward); :meth:`Deds.scaled` shrinks every length for a smaller
robot. Masks: an action is allowed only where each predicate ``requires`` names for it is true
(Stop always). A state is a **fail** state when no action but Stop is allowed, a **goal** state
when every ``goal`` term holds (``"name"``: the bit is set, ``"name=VALUE"``: the field has that
value, e.g. ``heading=E``).

>>> d = Deds(DedsSpec())
>>> d.encode({"front_clear": 1, "heading": HEADINGS.index("E")})
36
>>> d.decode(767)["previous_action"]
1
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from robotctl.common.checks import finite, require
from robotctl.errors import ConfigError
from robotctl.supervised.actions import ACTIONS

HEADINGS = ("N", "S", "E", "W", "NE", "SE", "NW", "SW")
"""Heading bins by code (the seeds' order)."""
_COMPASS = ("E", "NE", "N", "NW", "W", "SW", "S", "SE")  # 45-degree steps CCW from East
KINDS = {"scan_match": 1, "previous_action": 2, "sector_clear": 1, "heading": 3, "goal_region": 1}
"""Predicate kinds and their widths in bits."""
MEASURES = ("range", "forward")


@dataclass(frozen=True)
class PredicateSpec:
    """One field of the state (TOML ``[[corridor.state.fields]]``); lengths in m.

    Attributes:
        name: the field's name, unique in the layout.
        kind: one of :data:`KINDS`.
        from_deg, to_deg: sector of ``sector_clear``, degrees from the robot's right, in [0, 180].
        threshold_m: ``sector_clear``: a reading (or its forward component) below this blocks, m.
        measure: ``sector_clear``: "range" (the reading) or "forward" (its forward component).
        tolerance_m: ``scan_match``: a reading within this of the stored one matches, m.
        fraction: ``scan_match``: more than this fraction of readings must match, in (0, 1).
        half_size_m: ``goal_region``: half the side of the square around the goal, m.
    """

    name: str
    kind: str
    from_deg: float = 0.0
    to_deg: float = 180.0
    threshold_m: float = 1.0
    measure: str = "range"
    tolerance_m: float = 0.3
    fraction: float = 0.1
    half_size_m: float = 3.0

    def __post_init__(self) -> None:
        require("name", self.name, bool(self.name), "a field name")
        require("kind", self.kind, self.kind in KINDS,
                f"a predicate kind, one of {', '.join(KINDS)}")
        require("from_deg", self.from_deg, 0 <= self.from_deg < self.to_deg <= 180,
                "0 <= from_deg < to_deg <= 180")
        require("measure", self.measure, self.measure in MEASURES, f"one of {MEASURES}")
        for name in ("threshold_m", "tolerance_m", "half_size_m"):
            value = getattr(self, name)
            require(name, value, finite(value) and value > 0, "a length > 0 m")
        require("fraction", self.fraction, 0 < self.fraction < 1, "a fraction in (0, 1)")

    @property
    def bits(self) -> int:
        return KINDS[self.kind]


SEEDS_FIELDS = (
    PredicateSpec("scan_match", "scan_match", tolerance_m=0.3, fraction=0.1),
    PredicateSpec("previous_action", "previous_action"),
    PredicateSpec("right_clear", "sector_clear", from_deg=18, to_deg=112, threshold_m=1.0),
    # 900 mm safety + 500 mm move + 50 mm overshoot, measured along the direction of travel
    PredicateSpec("front_clear", "sector_clear", from_deg=68, to_deg=112, threshold_m=1.45,
                  measure="forward"),
    PredicateSpec("left_clear", "sector_clear", from_deg=68, to_deg=162, threshold_m=1.0),
    PredicateSpec("heading", "heading"),
    PredicateSpec("goal_region", "goal_region", half_size_m=3.0),
)
"""The seeds' 10-bit layout, MSB first, at the Pioneer's scale."""


@dataclass(frozen=True)
class DedsSpec:
    """A state layout, its masks and terminal conditions (TOML ``[corridor.state]``).

    Attributes:
        fields: the predicates, most significant first (default: the seeds' layout).
        requires: ``[action, predicate]`` pairs: the action is allowed only where the
            predicate is true.
        goal: terms that must all hold in a goal state: ``"name"`` or ``"name=VALUE"``.
    """

    fields: tuple[PredicateSpec, ...] = SEEDS_FIELDS
    requires: tuple[tuple[str, str], ...] = (
        ("forward", "front_clear"), ("right", "right_clear"), ("left", "left_clear"))
    goal: tuple[str, ...] = ("scan_match", "goal_region", "heading=E")

    def __post_init__(self) -> None:
        names = [f.name for f in self.fields]
        require("fields", names, bool(names) and len(set(names)) == len(names),
                "at least one field, names unique")
        require("fields", names, sum(f.bits for f in self.fields) <= 16,
                "at most 16 bits in all")
        for k in ("previous_action", "heading", "goal_region", "scan_match"):
            require("fields", names, sum(f.kind == k for f in self.fields) <= 1,
                    f"at most one {k} field")
        for i, (action, predicate) in enumerate(self.requires):
            require(f"requires[{i}]", action, action in ACTIONS[1:],
                    f"an action, one of {', '.join(ACTIONS[1:])}")
            require(f"requires[{i}]", predicate, predicate in names,
                    f"a field of the layout ({', '.join(names)})")
        for i, term in enumerate(self.goal):
            name, _, value = term.partition("=")
            require(f"goal[{i}]", term, name in names,
                    f"a field of the layout ({', '.join(names)})")
            if value:
                kind = next(f.kind for f in self.fields if f.name == name)
                known = HEADINGS if kind == "heading" else ACTIONS if (
                    kind == "previous_action") else ()
                require(f"goal[{i}]", term, value in known or value.isdigit(),
                        f"name=VALUE with VALUE a number or one of {', '.join(known) or '0, 1'}")


class Deds:
    """The encoder of one :class:`DedsSpec`: sensing -> state code, codes -> masks, terminals.

    Attributes:
        n_states: 2 ** (total bits).
        shifts: field name -> bit position of its least significant bit.
    """

    def __init__(self, spec: DedsSpec) -> None:
        self.spec = spec
        self.fields = {f.name: f for f in spec.fields}
        self.bits = sum(f.bits for f in spec.fields)
        self.n_states = 1 << self.bits
        self.shifts: dict[str, int] = {}
        shift = self.bits
        for f in spec.fields:
            shift -= f.bits
            self.shifts[f.name] = shift
        self._goal = [self._term(t) for t in spec.goal]
        self.allowed_table = np.stack([self._allowed(s) for s in range(self.n_states)])
        """(n_states, 4) bool: which actions each state allows."""

    def _term(self, term: str) -> tuple[str, int | None]:
        name, _, value = term.partition("=")
        if not value:
            return name, None
        kind = self.fields[name].kind
        names = HEADINGS if kind == "heading" else ACTIONS
        return name, names.index(value) if value in names else int(value)

    def scaled(self, factor: float) -> Deds:
        """The same layout with every length multiplied by ``factor`` (> 0)."""
        require("scale", factor, finite(factor) and factor > 0, "a factor > 0")
        fields = tuple(dataclasses.replace(
            f, threshold_m=f.threshold_m * factor, tolerance_m=f.tolerance_m * factor,
            half_size_m=f.half_size_m * factor) for f in self.spec.fields)
        return Deds(dataclasses.replace(self.spec, fields=fields))

    # -- codes ----------------------------------------------------------------------------------
    def encode(self, values: Mapping[str, int]) -> int:
        """Pack field values (missing ones 0) into a state code; ConfigError for an unknown
        field or a value that does not fit."""
        code = 0
        for name, value in values.items():
            if name not in self.fields:
                raise ConfigError(f"state field {name!r}: unknown, the layout has "
                                  f"{', '.join(self.fields)}")
            v = int(value)
            if not 0 <= v < 1 << self.fields[name].bits:
                raise ConfigError(f"state field {name!r}: value {value!r} does not fit in "
                                  f"{self.fields[name].bits} bits")
            code |= v << self.shifts[name]
        return code

    def decode(self, code: int) -> dict[str, int]:
        """Field values of state ``code`` (in [0, n_states))."""
        if not 0 <= int(code) < self.n_states:
            raise ConfigError(f"state {code!r}: expected a code in [0, {self.n_states})")
        return {n: (int(code) >> self.shifts[n]) & ((1 << f.bits) - 1)
                for n, f in self.fields.items()}

    def describe(self, code: int) -> str:
        """A one-line reading of ``code``, e.g. ``"36 = 0000100100: front_clear heading=E"``."""
        parts = []
        for name, value in self.decode(code).items():
            kind = self.fields[name].kind
            if kind == "heading":
                parts.append(f"heading={HEADINGS[value]}")
            elif kind == "previous_action":
                parts.append(f"after={ACTIONS[value]}")
            elif value:
                parts.append(name)
        return f"{code} = {code:0{self.bits}b}: {' '.join(parts)}"

    def _allowed(self, code: int) -> np.ndarray:
        values = self.decode(code)
        allowed = np.ones(len(ACTIONS), dtype=bool)
        for action, predicate in self.spec.requires:
            if not values[predicate]:
                allowed[ACTIONS.index(action)] = False
        return allowed

    def allowed(self, code: int) -> np.ndarray:
        """Bool mask over :data:`ACTIONS` of what state ``code`` allows."""
        return self.allowed_table[int(code)]

    def is_fail(self, code: int) -> bool:
        """No action but Stop is allowed."""
        return not self.allowed_table[int(code), 1:].any()

    def is_goal(self, code: int) -> bool:
        """Every goal term holds."""
        values = self.decode(code)
        return all(values[n] != 0 if v is None else values[n] == v for n, v in self._goal)

    # -- sensing --------------------------------------------------------------------------------
    def observe(
        self,
        *,
        scan: Sequence[float],
        pose: tuple[float, float, float],
        previous_action: int,
        goal_xy: tuple[float, float],
        goal_scan: Sequence[float] | None,
    ) -> int:
        """The state code of one sensing.

        Args:
            scan: range readings, m, over 180 degrees from the robot's right.
            pose: odometry (x m, y m, heading rad CCW from East).
            previous_action: code of the action that led here.
            goal_xy: the goal position, m, in odometry coordinates.
            goal_scan: the stored scan at the goal (same length as ``scan``); None: never
                matches.
        """
        ranges = np.asarray(scan, dtype=float)
        angles = np.radians((np.arange(len(ranges)) + 0.5) * 180.0 / max(1, len(ranges)))
        values = {}
        for name, f in self.fields.items():
            if f.kind == "sector_clear":
                inside = (np.degrees(angles) >= f.from_deg) & (np.degrees(angles) <= f.to_deg)
                measured = ranges * np.sin(angles) if f.measure == "forward" else ranges
                values[name] = int(not np.any(measured[inside] < f.threshold_m))
            elif f.kind == "scan_match":
                values[name] = int(goal_scan is not None and len(goal_scan) == len(ranges) and (
                    np.mean(np.abs(ranges - np.asarray(goal_scan)) <= f.tolerance_m)
                    > f.fraction))
            elif f.kind == "heading":
                values[name] = heading_bin(pose[2])
            elif f.kind == "goal_region":
                values[name] = int(abs(pose[0] - goal_xy[0]) <= f.half_size_m
                                   and abs(pose[1] - goal_xy[1]) <= f.half_size_m)
            else:
                values[name] = previous_action
        return self.encode(values)


def heading_bin(heading_rad: float) -> int:
    """Code (:data:`HEADINGS`) of the 45-degree bin centred nearest ``heading_rad``."""
    step = round(math.degrees(heading_rad) / 45.0) % 8
    return HEADINGS.index(_COMPASS[step])
