"""Range checks for configuration dataclasses: one rule per field, one message shape.

A config's ``__post_init__`` calls :func:`require` per field; the message names the field and
what was expected, and :func:`robotctl.runs.config.from_mapping` prefixes the file and table, so a
bad value in ``run.toml`` reads ``run.toml: centre.orientations: expected an integer >= 1, got 0``.
Comparisons are written so that NaN fails them.

Every duration, count and size has an upper bound a robot could mean, so nonsense (``1e300``
seconds, ``2**63 - 1`` steps, a network of 10^10 units) is refused in one line before anything
opens or allocates; the shared bounds are below, each field's own in its docstring.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

from robotctl.errors import ConfigError

MAX_DURATION_S = 3600.0
"""Longest duration of one thing a step or a move does (an action, a settle, a stop, a poll, a
move's timeout, a reconnection wait), s: an hour."""
MAX_EPISODES = 10**6
"""Most episodes in a run (or evaluation), and most episodes any schedule counts over."""
MAX_STEPS = 10**6
"""Most steps in one episode."""
MAX_SEED = 2**63 - 1
"""Largest seed: seeds are 0 .. 2**63 - 1 (what SQLite and TOML hold as an integer)."""
MAX_LENGTH_M = 10.0
"""Longest length of the robot or of one move, m."""


def require(name: str, value: Any, ok: bool, expected: str) -> None:
    """Raise ConfigError ``"<name>: expected <expected>, got <value>"`` unless ``ok``."""
    if not ok:
        raise ConfigError(f"{name}: expected {expected}, got {value!r}")


def count(value: Any, low: int, high: int) -> bool:
    """True for an integer (not a bool) in ``[low, high]``."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool) and (
        low <= value <= high)


def within(value: Any, low: float, high: float) -> bool:
    """True for a finite number in ``[low, high]`` (use ``> 0`` beside it for an open low)."""
    return finite(value) and low <= value <= high


def finite(value: float) -> bool:
    """True for a finite number (False for NaN and infinities)."""
    return isinstance(value, int | float) and math.isfinite(value)
