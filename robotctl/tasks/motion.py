"""Motion: how a task moves the robot while it carries out one action.

A task's :meth:`~robotctl.tasks.base.Task.act` gets a :class:`Motion` and uses it to drive:
timed wheels (:meth:`Motion.drive`) or a move completed by odometry (:meth:`Motion.drive_until`).
It never stops or senses for the step itself: :class:`robotctl.loop.env.RobotEnv` stops the motors,
waits the settle time and only then senses, in one place, whatever the task did.

While a view watches, a timed move's hold is cut into slices of :data:`SLICE_S` and
:meth:`HoldWatcher.between` of :attr:`Motion.watcher` is called between them (the env takes a
preview frame there): the wheel command and the hold's length stay the same, and no call comes
within a slice of the hold's end. A move completed by odometry gets no calls: one would delay
its stop.

:attr:`Motion.command_times` keeps when each move's wheel command went out (``time.monotonic()``
after the driver's ``set_wheels`` returned), so a profiler can tell how old the sensing was that
the command was chosen from, and :attr:`Motion.moved_s` how long the moves lasted, so it can
tell what a step cost beyond them (``robotctl profile``).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from typing import Protocol

from drivers.base import Driver, Sensors
from drivers.clock import Clock
from robotctl.errors import DriverTimeout


class HoldWatcher(Protocol):
    """Something that wants the moments of a timed hold (see the module docstring)."""

    def watching(self) -> bool:
        """Slice the hold starting now."""
        ...

    def between(self) -> None:
        """Called between two slices; quick (well under :data:`SLICE_S`)."""
        ...


SLICE_S = 0.08
"""Longest slice of a watched hold, s on the motion's clock (previews at up to 12.5 a second)."""


class Motion:
    """Wheel commands held on ``clock``'s time for the robot behind ``driver``.

    Attributes:
        command_times: ``time.monotonic()`` of the last ``KEPT_COMMANDS`` (64) moves' wheel
            commands, s, oldest first: each taken when ``set_wheels`` returned (the command
            sent; acknowledged too on links that acknowledge).
        watcher: slices timed holds while it watches (a view's live frames); None: never.
        moved_s: the moves' time so far, s on the clock: each timed move's ``seconds``, each
            move completed by odometry from its command to its last reading.
    """

    KEPT_COMMANDS = 64

    def __init__(self, driver: Driver, clock: Clock) -> None:
        self.driver, self.clock = driver, clock
        self.command_times: deque[float] = deque(maxlen=self.KEPT_COMMANDS)
        self.watcher: HoldWatcher | None = None
        self.moved_s = 0.0
        self._between_s = 0.0  # wall time the watcher's latest call took, s

    @property
    def commanded_at(self) -> float | None:
        """``time.monotonic()`` of the latest move's wheel command, s (None before the first)."""
        return self.command_times[-1] if self.command_times else None

    def _command(self, left: float, right: float) -> None:
        self.driver.set_wheels(left, right)
        self.command_times.append(time.monotonic())

    def drive(self, left: float, right: float, seconds: float) -> None:
        """Hold normalised wheel speeds (each in [-1, 1]) for ``seconds`` (> 0)."""
        self._command(left, right)
        self._hold(seconds)
        self.moved_s += seconds

    def _hold(self, seconds: float) -> None:
        """Let ``seconds`` pass on the clock; sliced while :attr:`watcher` watches."""
        watcher = self.watcher
        if watcher is None or not watcher.watching():
            self.clock.sleep(seconds)
            return
        end = self.clock.now() + seconds
        # a call gets at least a slice of room before the end, and more if the last one took it
        while end - self.clock.now() >= 2 * SLICE_S + self._between_s:
            self.clock.sleep(SLICE_S)
            t = time.perf_counter()
            watcher.between()
            self._between_s = time.perf_counter() - t
        self.clock.sleep(end - self.clock.now())

    def drive_until(
        self,
        left: float,
        right: float,
        done: Callable[[Sensors], bool],
        *,
        timeout_s: float,
        poll_s: float = 0.02,
    ) -> Sensors:
        """Hold the wheels until ``done(reading)`` is true, reading every ``poll_s`` seconds.

        Returns the reading that ended the move. Raises DriverTimeout (motors still running:
        the env stops them) when ``timeout_s`` passes first, e.g. a robot pushing a wall.
        """
        start = self.clock.now()
        self._command(left, right)
        try:
            self.clock.sleep(poll_s)
            reading = self.driver.read()
            while not done(reading):
                if self.clock.now() - start >= timeout_s:
                    raise DriverTimeout(
                        f"{self.driver.url}: move not completed within {timeout_s:g} s"
                    )
                self.clock.sleep(poll_s)
                reading = self.driver.read()
            return reading
        finally:
            self.moved_s += self.clock.now() - start
