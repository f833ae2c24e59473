"""The compact-state Q-learner: situations, the mirrored update, the greedy rule over tried turns,
checkpoints, a smoke run on the obstacle task through build()."""

from __future__ import annotations

import numpy as np
import pytest

from robotctl.errors import ConfigError
from robotctl.learners import CompactConfig, Experience, load_checkpoint, make_learner
from robotctl.learners.compact import SITUATIONS, _mirrored, situation
from robotctl.runs.build import build
from robotctl.runs.config import RunConfig, RunSpec
from robotctl.tasks import ObstacleConfig

CLEAR = np.full(8, 0.02)


def ring(**readings: float) -> np.ndarray:
    s = CLEAR.copy()
    for k, v in readings.items():
        s[int(k[1:])] = v
    return s


def test_situations_and_their_mirror_images():
    assert situation("freest", CLEAR) == 0
    assert situation("freest", ring(s0=0.5)) == 1 and situation("freest", ring(s5=0.5)) == 2
    left, right = ring(s1=0.7, s2=0.4), ring(s4=0.7, s3=0.4)  # the same pin, mirrored
    assert situation("freest", left) != situation("freest", right)
    assert _mirrored(situation("freest", left)) == situation("freest", right)
    n = SITUATIONS["freest"]
    assert sorted(_mirrored(x) for x in range(n)) == list(range(n))
    assert all(0 <= situation("right_wall", np.random.default_rng(k).random(8))
               < SITUATIONS["right_wall"] for k in range(50))


def test_each_experience_is_also_learned_mirrored():
    learner = make_learner("compact", 8, 1, CompactConfig(q_init=0.0, replay_contacts=0))
    left, right = ring(s1=0.7, s2=0.4), ring(s4=0.7, s3=0.4)
    learner.learn(Experience(left, np.array([0.5]), -1.0, left, done=True))
    x, mx = situation("freest", left), situation("freest", right)
    assert learner.table[x, 1] == -1.0 and learner.table[mx, 3] == -1.0, "turn 0.5 <-> -0.5"
    assert learner.visits.sum() == 2


def test_greedy_acts_on_tried_turns_only_and_deterministically():
    learner = make_learner("compact", 8, 1, CompactConfig(q_init=4.0, replay_contacts=0,
                                                          mirror=False))
    pin = ring(s2=0.5, s3=0.5, s4=0.3)  # ahead, a little right: the freest is the left
    assert learner.snapshot().greedy(pin) == pytest.approx([1.0]), "nothing tried: the freest"
    learner.learn(Experience(pin, np.array([0.0]), -1.0, pin, done=True))
    learner.learn(Experience(pin, np.array([-1.0]), -0.5, pin, done=True))
    p = learner.snapshot()
    # the untried turns still hold the optimistic 4.0, but only -1 and 0 were tried
    assert [p.greedy(pin)[0] for _ in range(3)] == [-1.0] * 3
    assert p.q_values(pin, np.array([[0.1], [-0.9]])) == pytest.approx([-1.0, -0.5])


def test_replayed_contacts_keep_their_lesson():
    cfg = CompactConfig(q_init=0.0, mirror=False, alpha=0.5, replay_contacts=4)
    learner = make_learner("compact", 8, 1, cfg)
    pin = ring(s2=0.9, s3=0.9)
    learner.learn(Experience(pin, np.array([0.0]), -1.0, CLEAR))
    for _ in range(20):  # free moves elsewhere; the contact is learned again each time
        learner.learn(Experience(CLEAR, np.array([0.0]), 1.0, CLEAR))
    # learned once, then replayed at its own step and at each of the 20 later ones
    assert learner.visits[situation("freest", pin), 2] == 1 + 21


def test_checkpoints_round_trip_and_bad_configs_are_refused(tmp_path):
    learner = make_learner("compact", 8, 1)
    learner.learn(Experience(ring(s2=0.9), np.array([0.5]), -1.0, CLEAR))
    learner.save(tmp_path / "c.npz")
    back = load_checkpoint(tmp_path / "c.npz")
    assert back.kind == "compact" and np.array_equal(back.table, learner.table)
    assert np.array_equal(back.visits, learner.visits)
    with pytest.raises(ConfigError, match="turns: expected turns symmetric about 0"):
        CompactConfig(turns=(1.0, 0.0))
    with pytest.raises(ConfigError, match="^features: expected"):
        CompactConfig(features="left_wall")
    with pytest.raises(ConfigError, match="expected the Khepera steering tasks' 8 IR"):
        make_learner("compact", 2, 1)


def test_compact_learns_the_obstacle_task_through_build():
    config = RunConfig(run=RunSpec(task="obstacle", learner="compact", episodes=2,
                                   eval_episodes=1), obstacle=ObstacleConfig(steps_per_episode=20))
    with build(config) as r:
        summary = r.execute()
        assert r.learner.visits.sum() >= 40
    assert summary["experiences_learned"] == 40
