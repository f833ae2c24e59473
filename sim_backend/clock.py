"""SimClock: the simulator's time. Sleeping advances the world."""

from __future__ import annotations

import time

from sim_backend.world import World


class SimClock:
    """Time of a simulated :class:`World`.

    ``sleep(dt)`` integrates the world for ``dt`` simulated seconds. With ``realtime=False`` it
    returns as soon as that is computed (runs go as fast as the CPU allows); with
    ``realtime=True`` it also waits until ``dt`` of wall time has passed since the previous
    deadline, so background threads get the time they would have on a robot.
    """

    def __init__(self, world: World, *, realtime: bool = False) -> None:
        self.world = world
        self.realtime = realtime
        self._deadline = time.monotonic()

    def now(self) -> float:
        return self.world.time_s

    def sleep(self, seconds: float) -> None:
        self.world.advance(seconds)
        if self.realtime:
            self._deadline = max(self._deadline + seconds, time.monotonic() - seconds)
            remaining = self._deadline - time.monotonic()
            if remaining > 0:
                time.sleep(remaining)
