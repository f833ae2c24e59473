"""Latency of the control step: the phases of ``robotctl profile``, its figures and its report.

:func:`profile` runs a built :class:`~robotctl.build.Run` (realtime clock) in two phases of
``seconds / 2`` each, one continuous run of episodes:

* **idle**: no experience is offered to the learner thread, which waits on its condition and
  never competes with the control thread for the CPU or the GIL (every record's ``learned`` is
  False);
* **busy**: normal learning: every experience is offered, and one arriving while the learner is
  still busy is dropped, as in any realtime run.

Per control step it keeps each stage's time (:data:`robotctl.loop.STAGES`: ``policy``, ``act``,
``capture``, ``classify``, ``read``, ``observe``, ``offer``; a stage the task does not use is
absent) and:

* ``loop``: one whole control step, from one step's end to the next's, less its moves' time
  (:attr:`robotctl.motion.Motion.moved_s`: ``action_time_s`` for the centre task, the turn and
  forward move for the steering tasks) and ``settle_time_s``: what a step costs beyond the
  action it carries out;
* ``motion``: that moves' time per step;
* ``sensing_age``: from a step's sensing (``sensed_at``) to the first wheel command of the next
  step, the action chosen from that sensing (:attr:`robotctl.motion.Motion.command_times`); kept
  for steps whose previous step was timed too, so each is at most the sum of their two ``loop``s;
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

:func:`report` turns the samples into strict JSON data (no NaN: null), :func:`table` into one
screen of text, :func:`draw_histograms` into a PNG (matplotlib, imported only there).
"""

from __future__ import annotations

import contextlib
import math
import os
import platform
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from robotctl.checkpoint import strict
from robotctl.clock import Clock
from robotctl.env import RobotEnv
from robotctl.errors import ConfigError
from robotctl.learners.base import Experience, Policy
from robotctl.learning import LearnerThread, UpdateTiming
from robotctl.loop import STAGES, Controller, EpisodeResult, StepRecord
from robotctl.motion import Motion

if TYPE_CHECKING:
    from robotctl.build import Run

PHASES = ("idle", "busy")
WARMUP_STEPS = 5
"""Steps at the start of each block (and learner updates at the start) that are not counted."""
PERCENTILES = (50, 90, 95, 99, 99.9)
LOOP_RATIO_MAX = 1.25
"""Acceptance: busy ``loop`` p99 at most this times idle ``loop`` p99."""
SWAP_P99_MAX_US = 100.0
"""Acceptance: ``swap`` p99 at most this, us."""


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


# -- the report ------------------------------------------------------------------------------
def figures(samples: Sequence[float], unit: str = "ms") -> dict[str, float | int | None]:
    """p50/p90/p95/p99/p99.9, max and count of ``samples`` (seconds) in ``unit`` ("ms" or
    "us"); the figures are None when there are no samples."""
    scale = {"ms": 1e3, "us": 1e6}[unit]
    x = np.asarray([v for v in samples if math.isfinite(v)], dtype=float) * scale
    out: dict[str, float | int | None] = {}
    values = np.percentile(x, PERCENTILES) if len(x) else [None] * len(PERCENTILES)
    for p, v in zip(PERCENTILES, values, strict=True):
        out[f"p{p:g}_{unit}"] = None if v is None else round(float(v), 4)
    out[f"max_{unit}"] = round(float(x.max()), 4) if len(x) else None
    out["count"] = int(len(x))
    return out


def _phased(result: ProfileResult, pick: Any, unit: str = "ms") -> dict[str, Any]:
    """The busy figures at the top level, and both phases' under "idle" and "busy"."""
    by_phase = {p: figures(pick(result.phases[p]), unit) for p in PHASES}
    return {**by_phase["busy"], **by_phase}


def machine() -> dict[str, Any]:
    """The machine the figures were measured on: CPU model, cores, OS, Python."""
    cpu, os_name = platform.processor(), platform.platform()
    with contextlib.suppress(OSError):
        cpu = next((line.split(":", 1)[1].strip() for line in
                    Path("/proc/cpuinfo").read_text().splitlines()
                    if line.startswith("model name")), cpu)
    with contextlib.suppress(OSError):
        release = dict(line.split("=", 1) for line in
                       Path("/etc/os-release").read_text().splitlines() if "=" in line)
        os_name = release.get("PRETTY_NAME", os_name).strip('"')
    return {"cpu": cpu, "cores": os.cpu_count(), "os": os_name,
            "python": platform.python_version(), "gil_switch_interval_s": sys.getswitchinterval()}


def report(result: ProfileResult, **extra: Any) -> dict[str, Any]:
    """The profile as JSON data (see the module docstring); ``extra`` is merged in.

    Times are in ms, ``swap`` in us; each figure set has p50/p90/p95/p99/p99.9, max and count,
    the busy phase's at the top level and each phase's under ``idle`` and ``busy``.
    """
    present = [name for name in STAGES if any(name in s.stages for s in result.phases.values())]
    present += sorted({n for s in result.phases.values() for n in s.stages} - set(present))
    loop = {p: figures(result.phases[p].loop) for p in PHASES}
    ratio = _ratio(loop["busy"]["p99_ms"], loop["idle"]["p99_ms"])
    swap = _phased(result, lambda s: s.swap, "us")
    phases = {
        p: {"steps": s.steps, "counted": s.counted,
            "episodes": len(s.episodes), "offered": s.offered,
            "learned": s.accepted if p == "busy" else 0,
            "dropped": s.offered - s.accepted, "wall_s": round(s.wall_s, 3)}
        for p, s in result.phases.items()
    }
    phases["busy"]["learned"] = result.learned
    out = {
        **result.info,
        "machine": machine(),
        "phases": phases,
        "stages": {name: _phased(result, lambda s, n=name: s.stages.get(n, ()))
                   for name in present},
        "loop": {**loop, "p99_ratio": ratio},
        "motion": _phased(result, lambda s: s.motion),
        "sensing_age": _phased(result, lambda s: s.sensing_age),
        "swap": swap,
        "learner_update": {
            "count": len(result.updates),
            "learn": figures([u.learn_s for u in result.updates]),
            "publish": figures([u.publish_s for u in result.updates]),
        },
        "experiences_dropped": result.dropped,
        "acceptance": {
            "loop_p99_ratio": ratio, "loop_p99_ratio_max": LOOP_RATIO_MAX,
            "swap_p99_us": swap["p99_us"], "swap_p99_us_max": SWAP_P99_MAX_US,
            "met": (ratio is not None and ratio <= LOOP_RATIO_MAX and swap["p99_us"] is not None
                    and swap["p99_us"] <= SWAP_P99_MAX_US),
        },
        **extra,
    }
    return strict(out)


def _ratio(a: float | None, b: float | None) -> float | None:
    return round(a / b, 3) if a is not None and b else None


def table(data: dict[str, Any]) -> str:
    """One screen of text: every stage's p50/p90/p99/p99.9, idle then busy (from :func:`report`)."""
    def row(label: str, fig: dict[str, Any], unit: str = "ms") -> str:
        cells = []
        for phase in PHASES:
            f = fig[phase]
            cells += [_cell(f.get(f"p{p:g}_{unit}")) for p in (50, 90, 99, 99.9)]
        return f"{label:<15}" + " ".join(cells[:4]) + " |" + " ".join(cells[4:]) + f"  {unit}"

    idle, busy = data["phases"]["idle"], data["phases"]["busy"]
    moves = data["motion"]["p50_ms"]
    lines = [
        f"robotctl profile: {data['driver']}, {data['task']}, {data['learner']}, action "
        f"{'-' if moves is None else f'{moves:.4g}'} ms (p50) + settle "
        f"{1e3 * data['settle_time_s']:g} ms, "
        f"2 x {data['phase_s']:g} s" + (f" in {data['blocks']} blocks each"
                                        if data.get("blocks", 1) > 1 else ""),
        f"idle: {idle['steps']} steps, {idle['learned']} learned; busy: {busy['steps']} steps, "
        f"{busy['learned']} learned, {busy['dropped']} dropped",
        "",
        f"{'':<15}{'idle p50':>8} {'p90':>7} {'p99':>7} {'p99.9':>7} |"
        f"{'busy p50':>8} {'p90':>7} {'p99':>7} {'p99.9':>7}",
    ]
    lines += [row(name, fig) for name, fig in data["stages"].items()]
    lines.append(row("loop - action", data["loop"]))
    lines.append(row("sensing age", data["sensing_age"]))
    lines.append(row("swap", data["swap"], "us"))
    for name in ("learn", "publish"):
        f = data["learner_update"][name]
        lines.append(f"{'learner ' + name:<15}{'':>32}|" + " ".join(
            _cell(f.get(f"p{p:g}_ms")) for p in (50, 90, 99, 99.9)) + "  ms")
    a = data["acceptance"]
    ratio = "n/a" if a["loop_p99_ratio"] is None else f"{a['loop_p99_ratio']:.2f}"
    swap = "n/a" if a["swap_p99_us"] is None else f"{a['swap_p99_us']:.1f} us"
    lines += ["", f"loop p99 busy/idle {ratio} (<= {a['loop_p99_ratio_max']:g}); swap p99 {swap} "
              f"(<= {a['swap_p99_us_max']:g} us): {'met' if a['met'] else 'NOT met'}"]
    return "\n".join(lines)


def _cell(v: float | None) -> str:
    if v is None:
        return f"{'-':>7}"
    return f"{v:>7.3f}" if v < 100 else f"{v:>7.1f}"


def draw_histograms(result: ProfileResult, path: Path, *, title: str = "") -> None:
    """A PNG of every stage's distribution, idle and busy overlaid, log-x (matplotlib)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FormatStrFormatter, LogLocator, NullFormatter

    panels: list[tuple[str, str, dict[str, list[float]]]] = []
    names = [n for n in STAGES if any(n in s.stages for s in result.phases.values())]
    for name in names:
        panels.append((name, "ms", {p: result.phases[p].stages.get(name, []) for p in PHASES}))
    panels.append(("loop - action", "ms", {p: result.phases[p].loop for p in PHASES}))
    panels.append(("sensing age", "ms", {p: result.phases[p].sensing_age for p in PHASES}))
    panels.append(("swap", "us", {p: result.phases[p].swap for p in PHASES}))
    panels.append(("learner learn / publish", "ms", {
        "learn": [u.learn_s for u in result.updates],
        "publish": [u.publish_s for u in result.updates]}))
    cols = 3
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(11, 2.6 * rows), squeeze=False)
    for ax, (label, unit, series) in zip(axes.flat, panels, strict=False):
        scale = 1e6 if unit == "us" else 1e3
        data = {k: np.asarray(v, float)[np.isfinite(v)] * scale for k, v in series.items()}
        positive = np.concatenate([d[d > 0] for d in data.values()] + [np.empty(0)])
        if len(positive):
            lo, hi = positive.min() / 1.2, positive.max() * 1.2
            bins = np.geomspace(lo, hi, 50)
            for key, d in data.items():
                if len(d):
                    ax.hist(np.clip(d, lo, None), bins=bins, histtype="stepfilled", alpha=0.55,
                            label=f"{key} ({len(d)})")
            ax.set_xscale("log")
            subs = (1.0, 2.0, 5.0) if hi / lo < 100 else (1.0,)
            ax.xaxis.set_major_locator(LogLocator(base=10, subs=subs))
            ax.xaxis.set_major_formatter(FormatStrFormatter("%g"))
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.legend(fontsize=7)
        ax.set_title(label, fontsize=9)
        ax.set_xlabel(unit, fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
