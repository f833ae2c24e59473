"""Clocks: where the controller's time comes from.

``RealClock`` is the wall clock. A simulator driver brings its own clock (``driver.clock``) whose
``sleep`` advances the simulated world, so a simulated run goes as fast as the CPU allows.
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


def clock_for(driver: object) -> Clock:
    """The clock that drives ``driver``'s world: its own ``clock`` if it has one, else real time."""
    clock = getattr(driver, "clock", None)
    return clock if clock is not None else RealClock()
