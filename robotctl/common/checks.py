"""Range checks for configuration dataclasses: one rule per field, one message shape.

A config's ``__post_init__`` calls :func:`require` per field; the message names the field and
what was expected, and :func:`robotctl.runs.config.from_mapping` prefixes the file and table, so a
bad value in ``run.toml`` reads ``run.toml: centre.orientations: expected an integer >= 1, got 0``.
Comparisons are written so that NaN fails them.
"""

from __future__ import annotations

import math
from typing import Any

from robotctl.errors import ConfigError


def require(name: str, value: Any, ok: bool, expected: str) -> None:
    """Raise ConfigError ``"<name>: expected <expected>, got <value>"`` unless ``ok``."""
    if not ok:
        raise ConfigError(f"{name}: expected {expected}, got {value!r}")


def finite(value: float) -> bool:
    """True for a finite number (False for NaN and infinities)."""
    return isinstance(value, int | float) and math.isfinite(value)
