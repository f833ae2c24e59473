"""Learning itself, end to end on the simulator: wire fitting must beat the random policy by a
wide margin, and the agent loop must hand the learner the state its action led to."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from robotctl.commands.sim import tail_mean
from robotctl.runs.build import build
from robotctl.runs.config import RunConfig


def config(learner: str, seed: int, episodes: int, steps: int = 100) -> RunConfig:
    c = RunConfig()
    return dataclasses.replace(
        c, run=dataclasses.replace(c.run, learner=learner, seed=seed, episodes=episodes,
                                   eval_episodes=0),
        centre=dataclasses.replace(c.centre, steps_per_episode=steps))


@pytest.mark.parametrize("seed", [0, 1])
def test_wire_fitting_beats_the_random_policy_by_a_wide_margin(seed):
    figures = {}
    for learner in ("wirefit", "random"):
        with build(config(learner, seed, 10)) as run:
            figures[learner] = tail_mean(run.execute(), 6, 10)
    # measured: wirefit 0.02-0.07, random 0.35 on these seeds
    assert figures["wirefit"] < 0.4 * figures["random"], figures


def test_the_learner_gets_the_next_state_the_env_sensed_after_the_action():
    seen = []
    with build(config("wirefit", 0, 2, steps=20)) as run:
        sensed = []
        step = run.env.step

        def recording_step(action):
            result = step(action)
            sensed.append(result[0])
            return result

        run.env.step = recording_step
        run.controller.hooks.append(seen.append)
        run.execute()
    assert len(seen) == len(sensed) == 40
    for k, r in enumerate(seen):
        e = r.experience
        np.testing.assert_array_equal(e.next_state, sensed[k])  # s' is what was sensed
        assert e.reward == pytest.approx(-np.hypot(*(e.next_state - 0.5)))  # r belongs to s'
        if r.step > 0:  # s is the previous step's s'
            np.testing.assert_array_equal(e.state, seen[k - 1].experience.next_state)
    moved = [not np.array_equal(r.experience.state, r.experience.next_state) for r in seen]
    assert sum(moved) > 30  # the robot moved: s' differs from s on most steps
