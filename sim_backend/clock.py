"""SimClock: the simulator's time. Sleeping advances the world."""

from __future__ import annotations

import math
import time

from sim_backend.world import World

_NS = 1_000_000_000
CATCH_UP_S = 0.5
"""Realtime: the most lateness, s, a sleep shorter than this makes up (see SimClock)."""


class SimClock:
    """Time of a simulated :class:`World`.

    The clock counts the time asked of it in whole nanoseconds, carrying the fraction: ``now()``
    is the world's time when the clock was made plus every ``sleep`` since, so many short sleeps
    add up (a thousand ``sleep(0.001)`` are one second, not zero and not ten). Every ``sleep(s)``
    with ``s > 0`` moves ``now()`` forward by at least one nanosecond, so a caller waiting for a
    deadline with ``while clock.now() < end: clock.sleep(end - clock.now())`` always gets there,
    whatever float rounding ``end - now()`` has.

    The world moves in whole physics steps and is never behind the clock: after a sleep it stands
    at the first step at or after ``now()`` (at most one step ahead; the part of a step already
    simulated is carried into the next sleep, not simulated twice). A sleep of a whole number of
    steps, the usual case, leaves the world's ``time_s`` equal to ``now()``.

    With ``realtime=False`` a sleep returns as soon as its steps are computed (runs go as fast as
    the CPU allows); with ``realtime=True`` it also waits until the time asked has passed on the
    wall clock since the previous deadline, so background threads get the time they would have on
    a robot. The first deadline starts at the first ``sleep``, not when the clock is made: the time
    spent building a driver (renderer, camera) is not taken out of its first action. A caller
    that comes late catches up (shorter waits) by up to the sleep's length or
    :data:`CATCH_UP_S`, whichever is longer, so that a 0.5 s hold sleeps its wall time whether it
    is one sleep or a view's 80 ms slices (robotctl.tasks.motion); time lost beyond that (a pause, a
    stopped process) is not made up in a burst of short waits.
    """

    def __init__(self, world: World, *, realtime: bool = False) -> None:
        self.world = world
        self.realtime = realtime
        self._step_ns = max(1, round(world.physics_dt_s * _NS))
        self._now_ns = world.ticks * self._step_ns
        self._carry_ns = 0.0  # asked but below a nanosecond, in [-0.5, 0.5]
        self._deadline: float | None = None  # wall-clock deadline, set by the first sleep

    def align(self) -> None:
        """Move ``now()`` forward to the world's time (at most one physics step; no physics
        runs), so that what follows does not depend on the phase earlier sleeps left: a placed
        robot's episode replays exactly whatever durations the episodes before it slept."""
        self._now_ns = max(self._now_ns, self.world.ticks * self._step_ns)
        self._carry_ns = 0.0

    def now(self) -> float:
        """Simulated seconds: the world's time at creation plus every sleep since."""
        return self._now_ns / _NS

    def sleep(self, seconds: float) -> None:
        """Let ``seconds`` of simulated time pass; nothing for ``seconds <= 0``."""
        if not seconds > 0:  # also NaN, as RealClock
            return
        if math.isinf(seconds):
            raise ValueError("cannot sleep forever in a simulation: seconds must be finite")
        if self.realtime and self._deadline is None:
            self._deadline = time.monotonic()
        # whole nanoseconds, the fraction carried (1/30 s sleeps add up too), and at least one
        asked_ns = seconds * _NS + self._carry_ns
        whole_ns = max(1, math.floor(asked_ns + 0.5))
        self._carry_ns = max(-0.5, asked_ns - whole_ns)
        self._now_ns += whole_ns
        due = -(-self._now_ns // self._step_ns)  # the first step at or after now()
        if due > self.world.ticks:
            self.world.step(due - self.world.ticks)
        if self._deadline is not None:
            # a late caller catches up, by at most a sleep or CATCH_UP_S, whichever is longer
            behind = max(seconds, CATCH_UP_S)
            self._deadline = max(self._deadline + seconds, time.monotonic() - behind)
            remaining = self._deadline - time.monotonic()
            if remaining > 0:
                time.sleep(remaining)
