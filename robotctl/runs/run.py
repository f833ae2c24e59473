"""A built run (:class:`Run`): it runs its episodes and its greedy evaluation, and records as
it goes: every experience into ``run.db`` (batched off the control thread), and after every
episode the episode row, the checkpoint (atomically, with the number of episodes it has learned)
and ``summary.json``. :func:`~robotctl.runs.build.build` makes one.
"""

from __future__ import annotations

import contextlib
import math
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

from robotctl.common.atomic_files import write_json
from robotctl.errors import DriverError
from robotctl.learners import Learner
from robotctl.loop.controller import Controller, EpisodeResult
from robotctl.loop.env import RobotEnv
from robotctl.loop.learner_thread import LearnerThread
from robotctl.runs.checkpoints import keep_previous
from robotctl.runs.config import RunConfig
from robotctl.runs.directory import RunDirectory
from robotctl.runs.dynamic_upa import DynamicUPA
from robotctl.runs.store import RunStore

SUMMARY = "summary.json"
TIMING = "timing.json"
DYNAMIC_UPA = "dynamic_upa.json"


def versions() -> dict[str, str]:
    """Versions of Python and of the packages a run's numbers depend on."""
    found = {"python": platform.python_version()}
    for name in ("robotctl", "numpy", "opencv-python-headless", "pymunk", "dbus-next"):
        with contextlib.suppress(metadata.PackageNotFoundError):
            found[name] = metadata.version(name)
    return found


@dataclass
class Run:
    """A built run: its env, learner, controller and (with a directory) its records.

    Use it as a context manager; :meth:`execute` runs the remaining episodes.
    """

    config: RunConfig
    env: RobotEnv
    learner: Learner
    thread: LearnerThread
    controller: Controller
    directory: RunDirectory | None = None
    store: RunStore | None = None
    results: list[EpisodeResult] = field(default_factory=list)
    evaluation: list[EpisodeResult] = field(default_factory=list)
    evaluated: dict | None = None  # a finished evaluation a resume found in summary.json
    dynamic: DynamicUPA | None = None  # Dynamic-UPA tuning the task's RF while it learns
    previous: dict[str, float] = field(default_factory=dict)
    _stack: contextlib.ExitStack = field(default_factory=contextlib.ExitStack)
    _wall0: float = field(default_factory=time.monotonic)

    @property
    def out(self) -> Path | None:
        return self.directory.path if self.directory is not None else None

    def execute(
        self,
        on_episode: Callable[[EpisodeResult], None] | None = None,
        *,
        on_evaluation: Callable[[EpisodeResult], None] | None = None,
        keep_partial: bool = False,
    ) -> dict:
        """Run the episodes not yet done, then the greedy evaluation (``run.eval_episodes``);
        returns the summary (also written to summary.json).

        After every episode its row and experiences are committed to the store, then the
        checkpoint and summary.json are written; the motors stop on every way out. The
        evaluation learns nothing and is not stored: it is summary.json's ``evaluation``, run
        again by a resume that finds it missing or unfinished (the same checkpoint and seed give
        the same one).

        Args:
            on_episode: called with every finished episode.
            on_evaluation: called with every finished evaluation episode.
            keep_partial: a training episode cut short by a signal or a lost link is recorded as
                finished (outcome "interrupted" or "disconnected") and checkpointed, so a resumed
                run goes on with the next one (the daemon: nothing the robot learned is lost).
                Without it the unfinished episode is run again on resume (lockstep runs then
                equal uninterrupted ones).
        """
        cpu0, steps0 = time.process_time(), self.controller.steps
        spec = self.config.run

        def finished(e: EpisodeResult) -> None:
            self.results.append(e)
            if self.store is not None:
                self.store.add_episode(e.to_json())
                self.store.flush()
            if self.out is not None:
                every = self.config.daemon.checkpoint_every
                if len(self.results) % every == 0 or len(self.results) == spec.episodes or (
                        e.outcome in ("interrupted", "disconnected")):
                    self._checkpoint()
                write_json(self.out / SUMMARY, self.summary())
            if on_episode is not None:
                on_episode(e)

        def evaluated(e: EpisodeResult) -> None:
            self.evaluation.append(e)
            if on_evaluation is not None:
                on_evaluation(e)

        try:
            with self.thread:
                try:
                    self.controller.run(
                        self.config.run.episodes, first=len(self.results), on_episode=finished
                    )
                    if self.evaluated is None:
                        self.evaluation.clear()
                        self.controller.run(spec.eval_episodes, on_episode=evaluated,
                                            evaluation=True)
                except (DriverError, KeyboardInterrupt) as e:
                    cut = "disconnected" if isinstance(e, DriverError) else "interrupted"
                    training = len(self.results) < spec.episodes
                    partial = self.controller.in_progress(cut) if keep_partial and training \
                        else None
                    if partial is not None:
                        self.thread.stop()  # the last update lands before the checkpoint
                        finished(partial)
                    raise
        finally:
            if self.store is not None:
                self.store.flush()
            if self.out is not None:
                write_json(self.out / SUMMARY, self.summary())
                steps, cpu = self.controller.steps - steps0, time.process_time() - cpu0
                if self.dynamic is not None:
                    write_json(self.out / DYNAMIC_UPA, self.dynamic.to_json())
                write_json(self.out / TIMING, {
                    "wall_s": time.monotonic() - self._wall0, "cpu_s": cpu, "steps": steps,
                    "cpu_ms_per_step": 1000 * cpu / max(1, steps),
                })
        return self.summary()

    def _checkpoint(self) -> None:
        """Write the checkpoint, keeping the previous one beside it (resume falls back to it)."""
        path = keep_previous(self.out)
        extra: dict = {"episodes": len(self.results)}
        if self.dynamic is not None:
            extra["dynamic_upa"] = self.dynamic.state()
        self.thread.save(path, extra=extra)

    def summary(self) -> dict:
        """The run so far: ``summary.json``'s content."""
        spec = self.config.run
        offered = self.previous.get("offered", 0) + self.thread.offered
        learned = self.previous.get("learned", 0) + self.thread.learned
        return {
            "task": spec.task,
            "learner": spec.learner,
            "seed": spec.seed,
            "clock": spec.clock,
            "wall_s": round(self.previous.get("wall_s", 0.0) + time.monotonic() - self._wall0, 3),
            "complete": len(self.results) == spec.episodes,
            "experiences_offered": offered,
            "experiences_learned": learned,
            "experiences_dropped": offered - learned,
            "steps": sum(e.steps for e in self.results),
            "config": self.config.to_json(),
            "episodes": [e.to_json() for e in self.results],
            "evaluation": self.evaluated or evaluation_summary(self.evaluation,
                                                               spec.eval_episodes),
        }

    def close(self) -> None:
        """Stop the robot, close the store, the driver and camera, and release the directory."""
        self._stack.close()

    def __enter__(self) -> Run:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def evaluation_summary(results: list[EpisodeResult], planned: int) -> dict | None:
    """summary.json's ``evaluation``: ``{"episodes", "final_distance", "mean_final_distance",
    "returns", "mean_return", "outcomes"}`` once all ``planned`` evaluation episodes ran, else
    None; the distance's mean ignores episodes without one (null if none has one: a task
    without a distance, whose figure is the return, the sum of its rewards)."""
    if planned == 0 or len(results) < planned:
        return None
    finals = [e.final_distance for e in results]
    measured = [d for d in finals if math.isfinite(d)]
    return {
        "episodes": len(results),
        "final_distance": [d if math.isfinite(d) else None for d in finals],
        "mean_final_distance": sum(measured) / len(measured) if measured else None,
        "returns": [e.return_ for e in results],
        "mean_return": sum(e.return_ for e in results) / len(results),
        "outcomes": [e.outcome for e in results],
    }
