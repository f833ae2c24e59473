"""LearnerThread: offer never blocks in realtime, drops while busy, drops nothing in lockstep."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from robotctl.learners.base import Experience, Learner
from robotctl.loop.learner_thread import LearnerError, LearnerThread


class GatedLearner(Learner):
    """A fake learner whose learn() waits until the test opens the gate; counts what it learned."""

    kind = "gated"

    def __init__(self, gate: threading.Event) -> None:
        self.gate = gate
        self.seen: list[float] = []
        self.entered = threading.Event()

    def learn(self, experience: Experience) -> None:
        self.entered.set()
        if not self.gate.wait(10):
            raise RuntimeError("gate never opened")
        self.seen.append(experience.reward)

    def snapshot(self):
        return tuple(self.seen)

    def save(self, path):
        """A fake has nothing worth keeping."""


class FailingLearner(GatedLearner):
    def learn(self, experience: Experience) -> None:
        raise ValueError("boom")


def exp(r: float) -> Experience:
    z = np.zeros(2)
    return Experience(z, z, r, z, False)


def test_realtime_offer_does_not_wait_and_drops_while_busy():
    gate = threading.Event()
    learner = GatedLearner(gate)
    with LearnerThread(learner, lockstep=False, timeout_s=10) as thread:
        assert thread.offer(exp(1.0))
        assert learner.entered.wait(5)
        t0 = time.monotonic()
        results = [thread.offer(exp(float(i))) for i in range(2, 12)]
        blocked_s = time.monotonic() - t0
        assert results == [False] * 10
        assert blocked_s < 5, "offer() waited for a busy learner"
        assert thread.dropped == 10
        gate.set()
    assert learner.seen == [1.0]
    assert (thread.offered, thread.learned, thread.dropped) == (11, 1, 10)


def test_realtime_snapshot_published_after_learning():
    gate = threading.Event()
    gate.set()
    learner = GatedLearner(gate)
    with LearnerThread(learner, lockstep=False) as thread:
        assert thread.current() == ()
        thread.offer(exp(3.0))
        deadline = time.monotonic() + 5
        while thread.current() == () and time.monotonic() < deadline:
            time.sleep(0.001)
        assert thread.current() == (3.0,)


def test_lockstep_learns_everything_in_order_and_publishes_before_returning():
    gate = threading.Event()
    gate.set()
    learner = GatedLearner(gate)
    with LearnerThread(learner, lockstep=True) as thread:
        for i in range(50):
            assert thread.offer(exp(float(i)))
            assert thread.current() == tuple(float(j) for j in range(i + 1))
    assert (thread.offered, thread.learned, thread.dropped) == (50, 50, 0)


def test_learner_failure_reaches_the_control_thread():
    learner = FailingLearner(threading.Event())
    thread = LearnerThread(learner, lockstep=True, timeout_s=5)
    thread.start()
    with pytest.raises(LearnerError, match="boom"):
        thread.offer(exp(0.0))
    with pytest.raises(LearnerError):
        thread.stop()


def test_lockstep_times_out_instead_of_hanging():
    learner = GatedLearner(threading.Event())  # never opens
    thread = LearnerThread(learner, lockstep=True, timeout_s=0.2)
    thread.start()
    with pytest.raises(LearnerError, match="within 0.2 s"):
        thread.offer(exp(0.0))
    learner.gate.set()
    thread.stop()
