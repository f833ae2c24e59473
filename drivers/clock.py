"""Clocks: where the controller's time comes from.

``RealClock`` is the wall clock. A simulator driver brings its own clock
(``driver.simulation.clock``) whose ``sleep`` advances the simulated world, so a simulated run
goes as fast as the CPU allows; :func:`drivers.base.clock_for` picks a driver's. This module
imports nothing of the project.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float:
        """Seconds since an arbitrary origin, monotonic."""
        ...

    def sleep(self, seconds: float) -> None:
        """Let ``seconds`` of this clock's time pass (a simulator steps its world meanwhile)."""
        ...


class RealClock:
    """Wall-clock time from ``time.monotonic``."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)
