"""The rasterised Q-table (eq. 7) and the random baseline learner."""

from __future__ import annotations

import numpy as np
import pytest

from robotctl.errors import ConfigError
from robotctl.learners import Experience, RasterConfig, load_checkpoint, make_learner
from robotctl.learners.table import Raster


def test_eq7_update_by_hand():
    cfg = RasterConfig(state_bins=(2,), action_bins=(2,), alpha=0.5, gamma=0.9)
    learner = make_learner("raster", 2, 2, cfg, seed=0)
    s, s2 = np.array([0.2, 0.2]), np.array([0.7, 0.7])
    a, a2 = np.array([-0.5, -0.5]), np.array([0.5, 0.5])
    learner.learn(Experience(s2, a2, 2.0, s2, done=True))  # Q(s2, a2) = 0 + 0.5 (2 - 0) = 1
    learner.learn(Experience(s, a, -1.0, s2))  # target -1 + 0.9 * 1 = -0.1: Q = -0.05
    learner.learn(Experience(s, a, -1.0, s2))  # Q = -0.05 + 0.5 (-0.1 + 0.05) = -0.075
    policy = learner.snapshot()
    np.testing.assert_allclose(policy.q_values(s, np.array([a, a2])), [-0.075, 0.0])
    np.testing.assert_allclose(policy.q_values(s2, np.array([a2, a])), [1.0, 0.0])
    assert np.count_nonzero(learner.table) == 2


def test_state_raster_boundaries():
    raster = Raster(np.array([10, 10]), np.zeros(2), np.ones(2))
    points = np.array([[0.0, 0.0], [1.0, 1.0], [0.0999, 0.1], [0.95, 0.05], [-0.3, 1.7]])
    np.testing.assert_array_equal(raster.index(points), [0, 99, 1, 90, 9])


def test_action_cells_centres_and_nearest():
    raster = Raster(np.array([5, 5]), -np.ones(2), np.ones(2))
    centres = raster.centres()
    assert centres.shape == (25, 2)
    np.testing.assert_allclose(np.unique(centres[:, 0]), [-0.8, -0.4, 0.0, 0.4, 0.8])
    np.testing.assert_array_equal(raster.index(centres), np.arange(25))
    np.testing.assert_array_equal(raster.index(np.array([[-1.0, 1.0], [0.19, -0.21]])), [4, 11])


def test_greedy_is_the_centre_of_the_best_cell():
    learner = make_learner("raster", 2, 2, seed=0)
    s = np.array([0.33, 0.71])
    learner.learn(Experience(s, np.array([0.35, -0.9]), 1.0, s, done=True))
    np.testing.assert_allclose(learner.snapshot().greedy(s), [0.4, -0.8])
    np.testing.assert_allclose(learner.snapshot().greedy(np.array([0.36, 0.79])), [0.4, -0.8])


def test_ties_are_broken_by_the_seed_not_the_first_cell():
    states = np.random.default_rng(0).random((40, 2))
    p0, p0b, p1 = (make_learner("raster", 2, 2, seed=s).snapshot() for s in (0, 0, 1))
    g0 = np.array([p0.greedy(s) for s in states])
    np.testing.assert_array_equal(g0, [p0b.greedy(s) for s in states])
    assert not np.array_equal(g0, [p1.greedy(s) for s in states])
    assert len(np.unique(g0, axis=0)) > 5


def test_per_dimension_rasters():
    cfg = RasterConfig(
        state_bins=(4, 3), state_low=(0.0, -1.0), state_high=(1.0, 1.0), action_bins=(3,)
    )
    learner = make_learner("raster", 2, 2, cfg)
    assert learner.table.shape == (12, 9)
    np.testing.assert_array_equal(learner.states.index(np.array([[1.0, -1.0], [0.3, 0.1]])), [9, 4])
    with pytest.raises(ConfigError, match="raster.state_bins: expected 1 or 2 values, got 3"):
        make_learner("raster", 2, 2, RasterConfig(state_bins=(2, 2, 2)))
    with pytest.raises(ConfigError, match="^alpha: expected"):
        RasterConfig(alpha=0.0)


def test_snapshot_independent_and_checkpoint_round_trip(tmp_path):
    learner = make_learner("raster", 2, 2, RasterConfig(state_bins=(6, 4)), seed=3)
    rng = np.random.default_rng(0)
    for _ in range(200):
        learner.learn(
            Experience(rng.random(2), rng.uniform(-1, 1, 2), -rng.random(), rng.random(2))
        )
    policy = learner.snapshot()
    states, actions = rng.random((30, 2)), rng.uniform(-1, 1, (25, 2))
    before = [policy.q_values(s, actions) for s in states]
    learner.save(tmp_path / "t.npz")
    loaded = load_checkpoint(tmp_path / "t.npz")
    assert loaded.kind == "raster" and loaded.config == learner.config
    for s, q in zip(states, before, strict=True):
        np.testing.assert_array_equal(loaded.snapshot().q_values(s, actions), q)
        np.testing.assert_array_equal(loaded.snapshot().greedy(s), policy.greedy(s))
    learner.learn(Experience(states[0], actions[0], 5.0, states[0], done=True))
    np.testing.assert_array_equal(policy.q_values(states[0], actions), before[0])


# The random baseline ------------------------------------------------------------------------


def test_random_policy_is_uniform_seeded_and_learns_nothing(tmp_path):
    learner = make_learner("random", 2, 2, seed=4)
    policy = learner.snapshot()
    learner.learn(Experience(np.zeros(2), np.zeros(2), 1.0, np.zeros(2)))
    actions = np.array([policy.greedy(np.array([0.5, 0.5])) for _ in range(4000)])
    assert actions.min() >= -1 and actions.max() <= 1
    np.testing.assert_allclose(actions.mean(0), 0, atol=0.05)
    np.testing.assert_allclose(actions.std(0), 1 / np.sqrt(3), atol=0.03)
    again = make_learner("random", 2, 2, seed=4).snapshot()
    np.testing.assert_array_equal([again.greedy(None) for _ in range(4000)], actions)
    assert np.all(policy.q_values(None, actions[:7]) == 0)

    learner.save(tmp_path / "r.npz")
    loaded = load_checkpoint(tmp_path / "r.npz")
    assert loaded.kind == "random"
    np.testing.assert_array_equal(loaded.snapshot().greedy(None), policy.greedy(None))
