"""The agent loop: a :class:`~robotctl.loop.env.RobotEnv`, a learner thread and an explorer.

Per step: read the executing policy (one reference), choose the action, step the env (act, stop,
settle, sense), offer the experience to the learner thread, call the step hooks with a
:class:`StepRecord` (the transition and every stage's timing). ``robotctl sim``, the daemon, the
profiler and the run store all listen through these hooks.

:meth:`Controller.run` with ``evaluation=True`` runs greedy evaluation episodes: the current
policy's greedy action, no exploration, nothing offered to the learner, starts from the
evaluation stream; their step records say ``evaluation=True`` (the run store leaves them out).
Given :class:`~robotctl.loop.reflexes.Reflexes`, training steps (never evaluation ones) use them: no
signal -> the reflex action instead of the explorer's (source "reflex"); a move that ended in
contact -> its forward step undone (:meth:`~robotctl.loop.env.RobotEnv.undo`) once the experience
is offered and the hooks have seen it, the next action chosen from the reading after the undo.

Safety: every way out of :meth:`Controller.run` (normal end, exception, Ctrl-C, SIGTERM turned
into KeyboardInterrupt by the CLI, a lost link) passes through a ``finally`` that stops the
motors; the env's owner still closes the driver, which stops them again.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from robotctl.common import seeding
from robotctl.errors import DriverError
from robotctl.learners.base import Experience, Policy
from robotctl.loop.env import RobotEnv
from robotctl.loop.explore import Explorer, Review, Reviewed
from robotctl.loop.learner_thread import LearnerThread
from robotctl.loop.reflexes import Reflexes

log = logging.getLogger(__name__)

STAGES = ("policy", "act", "capture", "classify", "read", "observe", "offer")
"""Stages of one control step, in the order they run; a stage the task does not use is absent."""


@dataclass(frozen=True)
class StepRecord:
    """One control step as the hooks see it.

    Attributes:
        episode: episode index (0-based); step: step index within it (0-based).
        experience: the transition (state, action, reward, next state, terminal).
        learned: the learner thread took it (False: dropped because it was busy).
        explore_p: probability that the action was random.
        timings: seconds per stage (:data:`STAGES`).
        sensed_at: ``time.monotonic()`` when the next state was sensed.
        info: the env's info for the step (task metrics, outcome, the camera's ``detections``).
        explored: the action was a random one (False: the policy's greedy action).
        policy: the policy snapshot that chose the action (a reference; frozen).
        evaluation: a greedy evaluation step (nothing offered, ``learned`` is False).
        source: what chose the action, one of :data:`robotctl.loop.explore.SOURCES`.
        vetoed: the action a person vetoed at this step (the robot stopped instead), or None.
        added_reward: reward a person added (included in ``experience.reward``).
    """

    episode: int
    step: int
    experience: Experience
    learned: bool
    explore_p: float
    timings: dict[str, float]
    sensed_at: float
    info: dict
    explored: bool = False
    policy: Policy | None = None
    evaluation: bool = False
    source: str = "greedy"
    vetoed: np.ndarray | None = None
    added_reward: float = 0.0


StepHook = Callable[[StepRecord], None]


@dataclass(frozen=True)
class EpisodeResult:
    """What one episode did; the rows of ``summary.json``'s ``episodes``.

    ``final_distance``/``mean_distance`` are the task's ``distance`` metric at the last step and
    averaged over the episode's steps (NaN when never measured: ``null`` in JSON);
    ``explore_p`` is the mean probability of a random action.
    """

    index: int
    steps: int
    final_distance: float
    mean_distance: float
    return_: float
    outcome: str
    explore_p: float
    start: str

    def to_json(self) -> dict:
        d = asdict(self)
        d["return"] = d.pop("return_")
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in d.items()}

    @classmethod
    def from_json(cls, row: dict) -> EpisodeResult:
        values = {("return_" if k == "return" else k): v for k, v in row.items()}
        for k in ("final_distance", "mean_distance"):
            values[k] = math.nan if values[k] is None else values[k]
        return cls(**values)


class Controller:
    """Runs episodes of ``env`` with ``learner`` in the background; see the module docstring.

    Args:
        env: the robot in its task (not closed here: the caller owns it).
        learner: the background learner thread (started by the caller).
        explorer: picks the executed action from the current policy.
        seed: seed of the exploration streams (one per episode).
        hooks: called after every step with its :class:`StepRecord`.
        review: a person who sees every chosen action before the robot carries it out (may
            replace or veto it, or add a reward); None: nobody.
        reflexes: the learning reflexes for training steps (the env's task must be a steering
            task); None: none.
    """

    def __init__(
        self,
        *,
        env: RobotEnv,
        learner: LearnerThread,
        explorer: Explorer,
        seed: int,
        hooks: Sequence[StepHook] = (),
        review: Review | None = None,
        reflexes: Reflexes | None = None,
    ) -> None:
        self.env, self.learner, self.explorer, self.review = env, learner, explorer, review
        self.reflexes = reflexes
        self.seed = seed
        self.hooks = list(hooks)
        self.steps = 0
        self._tally: _Tally | None = None

    def episode(self, index: int, *, evaluation: bool = False) -> EpisodeResult:
        """Run episode ``index`` to its end (terminal or the task's step limit); with
        ``evaluation``, greedy evaluation episode ``index`` (see the module docstring)."""
        rng = seeding.generator(self.seed, "explore", index)
        state, info = self.env.reset(options={"episode": index, "evaluation": evaluation})
        tally = self._tally = _Tally(index, info["start"])
        tally.final = info.get("distance", math.nan)
        if info["terminal"]:
            tally.outcome = info["outcome"]
        done = info["terminal"]
        while not done:
            t0 = time.perf_counter()
            policy = self.learner.current()
            reflexes = None if evaluation else self.reflexes
            reflex = reflexes.no_signal_action(state) if reflexes is not None else None
            if evaluation:
                action, p, explored = np.asarray(policy.greedy(state), float), 0.0, False
                source, reviewed = "greedy", Reviewed(action, "greedy")
            elif reflex is not None:
                action, p, explored, source = reflex, 0.0, False, "reflex"
                reviewed = Reviewed(action, source)
            else:
                choice = self.explorer.choose(policy, state, rng, episode=index)
                reviewed = (Reviewed(choice.action, choice.source) if self.review is None else
                            self.review.review(state, choice, episode=index, step=tally.steps))
                action, p, explored, source = (reviewed.action, choice.p, choice.random,
                                               reviewed.source)
            policy_s = time.perf_counter() - t0
            nxt, reward, terminated, truncated, info = self.env.step(action)
            reward += reviewed.added_reward
            t1 = time.perf_counter()
            experience = Experience(state, np.asarray(action, float), reward, nxt, terminated)
            learned = False if evaluation else self.learner.offer(experience)
            timings = {"policy": policy_s, **info["timings"], "offer": time.perf_counter() - t1}
            tally.add(reward, p, info.get("distance", math.nan))
            self.steps += 1
            record = StepRecord(index, tally.steps - 1, experience, learned, p, timings,
                                info["sensed_at"], info, explored, policy, evaluation, source,
                                reviewed.vetoed, reviewed.added_reward)
            for hook in self.hooks:
                hook(record)
            if terminated:
                tally.outcome = info["outcome"]
            done = terminated or truncated
            state = nxt
            if reflexes is not None and not done and reflexes.bumped(nxt):
                state = self.env.undo()
        self._tally = None
        return tally.result(tally.outcome)

    def in_progress(self, outcome: str) -> EpisodeResult | None:
        """The episode being run, as far as it got, ended with ``outcome`` (e.g. "interrupted"
        when a signal or a lost link cut it short); None between episodes."""
        return self._tally.result(outcome) if self._tally is not None else None

    def run(
        self,
        episodes: int,
        *,
        first: int = 0,
        on_episode: Callable[[EpisodeResult], None] | None = None,
        evaluation: bool = False,
    ) -> list[EpisodeResult]:
        """Run episodes ``first`` .. ``episodes - 1`` (greedy evaluation episodes with
        ``evaluation``); the motors are stopped on every way out."""
        results = []
        try:
            for i in range(first, episodes):
                results.append(self.episode(i, evaluation=evaluation))
                if on_episode is not None:
                    on_episode(results[-1])
        finally:
            try:
                self.env.driver.stop()
            except DriverError as e:
                log.error("could not stop the motors: %s", e)  # e names the link
        return results


class _Tally:
    """The running figures of one episode."""

    def __init__(self, index: int, start: str) -> None:
        self.index, self.start = index, start
        self.steps, self.total, self.p_sum = 0, 0.0, 0.0
        self.distances: list[float] = []
        self.final = math.nan
        self.outcome = "timeout"

    def add(self, reward: float, p: float, distance: float) -> None:
        self.steps += 1
        self.total += reward
        self.p_sum += p
        self.distances.append(distance)
        self.final = distance

    def result(self, outcome: str) -> EpisodeResult:
        final = float(self.final)
        return EpisodeResult(
            index=self.index,
            steps=self.steps,
            final_distance=final,
            mean_distance=float(np.mean(self.distances)) if self.distances else final,
            return_=float(self.total),
            outcome=outcome,
            explore_p=self.p_sum / self.steps if self.steps else 0.0,
            start=self.start,
        )
