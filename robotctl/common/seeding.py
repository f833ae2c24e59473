"""One seed, independent random streams: which part of a run draws from which.

Every stochastic path of a run takes its generator from here, keyed by the run's seed, a stream
name and, for per-episode streams, the episode index. Episode ``k``'s starts, camera noise and
exploration therefore do not depend on what happened in episodes before it, so two learners with
one seed face the same starts, and a resumed run replays exactly what an uninterrupted one would.

>>> a = generator(0, "explore", 3).random()
>>> a == generator(0, "explore", 3).random() != generator(0, "explore", 4).random()
True
"""

from __future__ import annotations

import numpy as np

STREAMS = ("learner", "starts", "noise", "explore", "split", "anneal", "evaluation")
"""learner: weights and replay (offline: per repeat); starts: each episode's start; noise: the
simulator's sensor noise per episode; explore: each episode's exploration; split: the offline
parameter test's train/test split per repeat; anneal: the simulated annealing's proposal and
acceptance draws per iteration; evaluation: the starts and noise of the greedy evaluation
episodes after training, apart from the training episodes'. New streams go at the end: a
stream's position is part of its key."""


def sequence(seed: int, stream: str, *index: int) -> np.random.SeedSequence:
    """The seed sequence of ``stream`` (one of :data:`STREAMS`), optionally per ``index``."""
    if stream not in STREAMS:
        raise ValueError(f"unknown random stream {stream!r}, expected one of {STREAMS}")
    return np.random.SeedSequence(seed, spawn_key=(STREAMS.index(stream), *index))


def generator(seed: int, stream: str, *index: int) -> np.random.Generator:
    """A generator of ``stream`` for ``seed`` (and ``index``)."""
    return np.random.default_rng(sequence(seed, stream, *index))


def integer(seed: int, stream: str, *index: int) -> int:
    """A 32-bit integer seed of ``stream``, for components that take an ``int``."""
    return int(sequence(seed, stream, *index).generate_state(1)[0])
