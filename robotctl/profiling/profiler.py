"""Latency of the control step: the phases of ``robotctl profile``, its figures and its report.

:func:`profile` runs a built :class:`~robotctl.runs.run.Run` (realtime clock) in two phases of
``seconds / 2`` each, one continuous run of episodes:

* **idle**: no experience is offered to the learner thread, which waits on its condition and
  never competes with the control thread for the CPU or the GIL (every record's ``learned`` is
  False);
* **busy**: normal learning: every experience is offered, and one arriving while the learner is
  still busy is dropped, as in any realtime run.

Per control step it keeps each stage's time (:data:`robotctl.loop.controller.STAGES`: ``policy``,
``act``, ``capture``, ``classify``, ``read``, ``observe``, ``offer``; a stage the task does not use
is absent) and:

* ``loop``: one whole control step, from one step's end to the next's, less its moves' time
  (:attr:`robotctl.tasks.motion.Motion.moved_s`: ``action_time_s`` for the centre task, the turn and
  forward move for the steering tasks) and ``settle_time_s``: what a step costs beyond the
  action it carries out;
* ``motion``: that moves' time per step;
* ``sensing_age``: from a step's sensing (``sensed_at``) to the first wheel command of the next
  step, the action chosen from that sensing (:attr:`robotctl.tasks.motion.Motion.command_times`);
  kept for steps whose previous step was timed too, so each is at most the sum of their two
  ``loop``s;
* ``swap``: the control thread's read of the newest published model
  (``LearnerThread.current()``, one reference read), in microseconds;
* the learner's ``learn`` and ``publish`` time per update (``LearnerThread.update_times``).

The first step of an episode has no previous step in it: it gives stage times, but no ``loop`` or
``sensing_age``. The first :data:`WARMUP_STEPS` steps of each phase (and the learner's first
updates) are not counted. ``blocks > 1`` alternates shorter idle and busy blocks instead (each
with its warm-up), so that on a shared machine both phases meet the same background load.

A simulator's realtime clock holds a fixed period (each sleep ends at a deadline carried from the
previous one), which would hide the step's own time inside the next action; the profile paces it
like a robot's instead (:class:`PacedClock`): an action lasts its time from the wheel command on.

:func:`robotctl.profiling.report.report` turns the samples into strict JSON data (no NaN:
null), :func:`robotctl.profiling.report.table` into one screen of text,
:func:`robotctl.plots.profile_histograms` into a PNG.
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from drivers.clock import Clock
from robotctl.errors import ConfigError
from robotctl.learners.base import Experience, Policy
from robotctl.loop.controller import Controller, EpisodeResult, StepRecord
from robotctl.loop.env import RobotEnv
from robotctl.loop.learner_thread import LearnerThread, UpdateTiming
from robotctl.tasks.motion import Motion

if TYPE_CHECKING:
    from robotctl.runs.run import Run

PHASES = ("idle", "busy")
WARMUP_STEPS = 5
"""Steps at the start of each block (and learner updates at the start) that are not counted."""


class PacedClock:
    """A simulator's clock paced like a robot's wall clock.

    ``sleep(s)`` simulates ``s`` seconds and returns ``s`` of wall time after it was called, not
    at a deadline carried over from the previous sleep: time the control thread spends between
    actions adds to its step as on a robot (``RealClock``), instead of being taken out of the next
    action. ``now()`` is the simulator's time.
    """

    def __init__(self, inner: Clock) -> None:
        self.inner = inner

    def now(self) -> float:
        return self.inner.now()

    def sleep(self, seconds: float) -> None:
        if not seconds > 0:
            return
        end = time.monotonic() + seconds
        self.inner.sleep(seconds)
        rest = end - time.monotonic()
        if rest > 0:
            time.sleep(rest)


def pace_like_a_robot(env: RobotEnv) -> bool:
    """Give a simulated ``env`` a :class:`PacedClock` (a robot's env is left alone); True if
    it did. Call it before the first step."""
    if env.driver.simulation is None or isinstance(env.clock, PacedClock):
        return False
    env.clock = PacedClock(env.clock)
    env.motion = Motion(env.driver, env.clock)
    return True


class _Finished(Exception):
    """The profile's time is up: raised from a hook to end the run (the motors stop)."""


class _PhasedLearner:
    """The learner thread as the profile's Controller sees it: times each read of the policy and
    offers experiences only while ``learning``."""

    def __init__(self, thread: LearnerThread) -> None:
        self.thread = thread
        self.learning = False
        self.last_swap_s = math.nan

    def current(self) -> Policy:
        began = time.perf_counter()
        policy = self.thread.current()
        self.last_swap_s = time.perf_counter() - began
        return policy

    def offer(self, experience: Experience) -> bool:
        return self.thread.offer(experience) if self.learning else False


@dataclass
class PhaseSamples:
    """What one phase measured; every time in seconds.

    Attributes:
        stages: per stage name, one time per counted step.
        loop: per counted step after an episode's first: the step less its moves and settling.
        motion: per such step: its moves' time.
        sensing_age: per counted step after an episode's first: sensing to the next command.
        swap: per counted step: the read of the published policy.
        steps: control steps run (warm-up included); counted: those timed.
        offered: experiences offered to the learner thread; accepted: offers it took (the rest
            were dropped).
        episodes: episodes the phase touched; wall_s: its duration; began: ``time.monotonic()``
            when it (its first block) began, NaN if it never did.
    """

    stages: dict[str, list[float]] = field(default_factory=dict)
    loop: list[float] = field(default_factory=list)
    motion: list[float] = field(default_factory=list)
    sensing_age: list[float] = field(default_factory=list)
    swap: list[float] = field(default_factory=list)
    steps: int = 0
    counted: int = 0
    offered: int = 0
    accepted: int = 0
    episodes: set[int] = field(default_factory=set)
    wall_s: float = 0.0
    began: float = math.nan


@dataclass
class ProfileResult:
    """The samples of a profile (:func:`profile`) and what it ran."""

    phases: dict[str, PhaseSamples]
    updates: list[UpdateTiming]
    learned: int
    dropped: int
    info: dict[str, Any]


class _Profiler:
    """The step hook of a profile: files each step's times under the current phase, and moves
    on to the next block (idle, busy, idle, ...) every ``block_s``."""

    def __init__(self, env: RobotEnv, learner: _PhasedLearner, block_s: float, blocks: int,
                 warmup: int) -> None:
        self.env, self.learner, self.block_s, self.warmup = env, learner, block_s, warmup
        self.blocks = 2 * blocks
        self.settle_s = env.config.settle_time_s
        self.block, self.phase = 0, PHASES[0]
        self.samples = {p: PhaseSamples() for p in PHASES}
        self.updates: list[UpdateTiming] = []
        self._learned = 0
        self.block_began = time.monotonic()
        self._in_block = 0  # steps run in the current block
        # episode, hook time, sensed_at, the motion's moved_s
        self._previous: tuple[int, float, float, float] | None = None
        self._previous_timed = False  # the previous step's loop was counted

    def begin(self) -> None:
        self.block_began = time.monotonic()
        self.samples[self.phase].began = self.block_began

    def hook(self, r: StepRecord) -> None:
        now = time.monotonic()
        s = self.samples[self.phase]
        s.steps += 1
        self._in_block += 1
        s.episodes.add(r.episode)
        if self.learner.learning:
            s.offered += 1
            s.accepted += r.learned
        timed = False
        moved = self.env.motion.moved_s
        if self._in_block > self.warmup:
            s.counted += 1
            for name, seconds in r.timings.items():
                s.stages.setdefault(name, []).append(seconds)
            s.swap.append(self.learner.last_swap_s)
            if self._previous is not None and self._previous[0] == r.episode:
                _, before, sensed, moved_before = self._previous
                s.motion.append(moved - moved_before)
                s.loop.append(now - before - (moved - moved_before) - self.settle_s)
                timed = True
                command = self._first_command_after(sensed)
                # only after a timed step: then every age is at most the sum of two loops
                if self._previous_timed and command is not None and command <= r.sensed_at:
                    s.sensing_age.append(command - sensed)
        self._previous, self._previous_timed = (r.episode, now, r.sensed_at, moved), timed
        self.check_time(now)

    def episode_done(self, e: EpisodeResult) -> None:
        self._previous = None
        self.collect_updates()
        self.check_time(time.monotonic())

    def collect_updates(self) -> None:
        """Take the learner's update timings since the last call (between episodes, so that an
        episode's worth stays far below what the thread keeps)."""
        self._learned, new = self.learner.thread.updates_since(self._learned)
        self.updates.extend(new)

    def check_time(self, now: float) -> None:
        if now - self.block_began < self.block_s:
            return
        self.samples[self.phase].wall_s += now - self.block_began
        self.block += 1
        if self.block == self.blocks:
            raise _Finished
        self.phase = PHASES[self.block % 2]
        if math.isnan(self.samples[self.phase].began):
            self.samples[self.phase].began = now
        self.block_began, self._in_block, self._previous_timed = now, 0, False
        self.learner.learning = self.phase == "busy"

    def _first_command_after(self, t: float) -> float | None:
        first = None
        for command in reversed(self.env.motion.command_times):
            if command <= t:
                break
            first = command
        return first


def profile(
    run: Run, seconds: float, *, blocks: int = 1, warmup: int = WARMUP_STEPS
) -> ProfileResult:
    """Run ``run``'s agent loop for ``seconds`` (> 0), half idle then half busy (module doc).

    ``run`` must use the realtime clock (its learner thread drops rather than waits); its
    controller's explorer and seed are used, the episodes go on until the time is up.
    ``blocks`` > 1 alternates that many idle and busy blocks of ``seconds / (2 * blocks)`` each
    (idle first), so that both phases meet the same background load on a shared machine;
    ``warmup`` steps at the start of every block are not counted.
    """
    if not seconds > 0 or not math.isfinite(seconds):
        raise ConfigError(f"profile: seconds must be a finite number > 0, got {seconds!r}")
    if blocks < 1:
        raise ConfigError(f"profile: blocks must be an integer >= 1, got {blocks!r}")
    if run.thread.lockstep:
        raise ConfigError("profile: the run must use the realtime clock ([run] clock)")
    paced = pace_like_a_robot(run.env)
    learner = _PhasedLearner(run.thread)
    profiler = _Profiler(run.env, learner, seconds / (2 * blocks), blocks, warmup)
    controller = Controller(env=run.env, learner=learner,  # type: ignore[arg-type]
                            explorer=run.controller.explorer, seed=run.controller.seed,
                            hooks=[profiler.hook])
    with run.thread:
        profiler.begin()
        with contextlib.suppress(_Finished):  # the time is up (the motors have stopped)
            controller.run(sys.maxsize, on_episode=profiler.episode_done)
    profiler.collect_updates()  # the thread has stopped: its last update is in
    loop = run.config.loop
    info = {
        "driver": run.env.driver.url, "task": run.config.run.task,
        "learner": run.config.run.learner, "clock": run.config.run.clock,
        "simulated": run.env.driver.simulation is not None, "paced_simulator": paced,
        "action_time_s": loop.action_time_s, "settle_time_s": loop.settle_time_s,
        "seconds": seconds, "phase_s": seconds / 2, "blocks": blocks, "warmup_steps": warmup,
        "learner_holdoff_s": run.thread.holdoff_s, "learner_nice": run.thread.nice,
    }
    return ProfileResult(profiler.samples, profiler.updates[warmup:], run.thread.learned,
                         run.thread.dropped, info)
