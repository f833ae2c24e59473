"""Exploration: epsilon-greedy, the adaptive wire-spread rule, seeding and config checks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from robotctl.errors import ConfigError
from robotctl.learners import make_learner
from robotctl.loop.explore import ExploreConfig, make_explorer, wire_spread
from robotctl.runs.build import build
from robotctl.runs.config import RunConfig

STATE = np.array([0.3, 0.6])


class FixedWires:
    """A policy whose wires are given (pure logic: the rule only reads wires)."""

    def __init__(self, u, q):
        self.u, self.q = np.asarray(u, dtype=float), np.asarray(q, dtype=float)

    def wires(self, state):
        return self.u, self.q

    def greedy(self, state):
        return self.u[np.argmax(self.q)]

    def q_values(self, state, actions):
        return np.zeros(len(actions))


def choose_many(config, policy, n=2000, seed=0):
    explorer, rng = make_explorer(config), np.random.default_rng(seed)
    results = [explorer.choose(policy, STATE, rng) for _ in range(n)]
    return np.array([c.action for c in results]), np.array([c.p for c in results])


def test_epsilon_zero_is_greedy():
    policy = make_learner("wirefit", 2, 2, seed=0).snapshot()
    actions, ps = choose_many(ExploreConfig(mode="epsilon", epsilon=0.0, decay_episodes=0),
                              policy, n=50)
    assert np.all(ps == 0)
    np.testing.assert_array_equal(actions, np.tile(policy.greedy(STATE), (50, 1)))


def test_epsilon_one_uniform_is_random_within_bounds():
    policy = FixedWires([[0.9, 0.9]], [0.0])
    actions, ps = choose_many(ExploreConfig(epsilon=1.0, sigma=0.0), policy, n=4000)
    assert np.all(ps == 1)
    assert actions.min() >= -1 and actions.max() <= 1
    np.testing.assert_allclose(actions.mean(0), 0, atol=0.05)
    np.testing.assert_allclose(actions.std(0), 1 / np.sqrt(3), atol=0.03)


def test_gaussian_random_actions_centre_on_greedy_and_are_clipped():
    policy = FixedWires([[0.2, 0.95]], [0.0])
    actions, _ = choose_many(ExploreConfig(epsilon=1.0, sigma=0.2), policy, n=4000)
    assert actions.min() >= -1 and actions.max() <= 1
    assert np.mean(actions[:, 1] == 1.0) > 0.3  # about 40% of draws clip at the top
    assert actions[:, 0].mean() == pytest.approx(0.2, abs=0.02)
    assert actions[:, 0].std() == pytest.approx(0.2, abs=0.02)


def test_epsilon_sets_the_fraction_of_random_actions():
    policy = FixedWires([[0.5, -0.5]], [0.0])
    actions, ps = choose_many(ExploreConfig(epsilon=0.3, sigma=0.2), policy, n=4000)
    assert np.all(ps == 0.3)
    assert np.mean(np.any(actions != [0.5, -0.5], axis=1)) == pytest.approx(0.3, abs=0.03)


def test_adaptive_probability_by_hand_and_independent_of_wire_count():
    u, q = [[0, 0], [1, 0], [0, 1]], [0.0, -1.0, -2.0]
    config = ExploreConfig(mode="adaptive", temperature=2.0)
    _, ps = choose_many(config, FixedWires(u, q), n=3)
    np.testing.assert_allclose(ps, np.exp(-1 / 2.0))
    _, ps_doubled = choose_many(config, FixedWires(u + u[1:], q + q[1:]), n=3)
    np.testing.assert_allclose(ps_doubled, ps)


def test_adaptive_probability_falls_as_wires_spread():
    rng = np.random.default_rng(0)
    layout, q = rng.uniform(-1, 1, (8, 2)), rng.normal(size=8)
    config = ExploreConfig(mode="adaptive", temperature=1.5)
    ps = [choose_many(config, FixedWires(layout * k, q), n=1)[1][0] for k in (0, 0.1, 0.4, 1)]
    assert ps[0] == 1.0
    assert np.all(np.diff(ps) < 0)
    assert wire_spread(layout[:1], q[:1]) == 0.0


def test_adaptive_with_a_real_wire_policy():
    policy = make_learner("wirefit", 2, 2, seed=0).snapshot()
    actions, ps = choose_many(ExploreConfig(mode="adaptive", temperature=1.5), policy, n=500)
    u, q = policy.wires(STATE)
    np.testing.assert_allclose(ps, np.exp(-wire_spread(u, q) / 1.5))
    assert 0 < ps[0] < 1
    greedy = np.all(actions == policy.greedy(STATE), axis=1)
    assert np.mean(~greedy) == pytest.approx(ps[0], abs=0.07)


def test_adaptive_needs_wires():
    raster = make_learner("raster", 2, 2).snapshot()
    config = ExploreConfig(mode="adaptive")
    with pytest.raises(ConfigError, match="adaptive.*RasterPolicy"):
        make_explorer(config).choose(raster, STATE, np.random.default_rng(0))
    with pytest.raises(ConfigError, match="adaptive.*'raster'"):
        make_explorer(config, learner="raster")
    make_explorer(config, learner="wirefit")


def test_none_is_greedy_and_seeded_runs_replay():
    policy = make_learner("wirefit", 2, 2, seed=1).snapshot()
    actions, ps = choose_many(ExploreConfig(mode="none"), policy, n=5)
    assert np.all(ps == 0) and np.all(actions == policy.greedy(STATE))
    for mode in ("epsilon", "adaptive"):
        a1, p1 = choose_many(ExploreConfig(mode=mode), policy, n=300, seed=7)
        a2, p2 = choose_many(ExploreConfig(mode=mode), policy, n=300, seed=7)
        a3, _ = choose_many(ExploreConfig(mode=mode), policy, n=300, seed=8)
        np.testing.assert_array_equal(a1, a2)
        np.testing.assert_array_equal(p1, p2)
        assert not np.array_equal(a1, a3)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"mode": "softmax"}, "^mode: expected"),
        ({"epsilon": 1.5}, "^epsilon: expected"),
        ({"sigma": -0.1}, "^sigma: expected"),
        ({"temperature": 0.0}, "^temperature: expected"),
        ({"epsilon": 0.2, "epsilon_min": 0.3, "decay_episodes": 5}, "^epsilon_min: expected"),
        ({"decay_episodes": -1}, "^decay_episodes: expected"),
    ],
)
def test_bad_config_values_name_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        ExploreConfig(**kwargs)


def test_a_decaying_epsilon_follows_the_seeds_linear_schedule():
    explorer = make_explorer(ExploreConfig(epsilon=0.9, epsilon_min=0.06, decay_episodes=14))
    schedule = [explorer.epsilon(k) for k in range(16)]
    expected = [0.90, 0.84, 0.78, 0.72, 0.66, 0.60, 0.54, 0.48, 0.42, 0.36, 0.30, 0.24, 0.18,
                0.12, 0.06, 0.06]
    np.testing.assert_allclose(schedule, expected, atol=1e-12)
    fixed = make_explorer(ExploreConfig(epsilon=0.3, decay_episodes=0))
    assert fixed.epsilon(50) == 0.3  # no decay: fixed


def test_the_default_epsilon_fades_to_its_minimum_by_episode_20():
    explorer = make_explorer()
    assert explorer.epsilon(0) == 0.5
    assert explorer.epsilon(10) == pytest.approx(0.275)
    assert explorer.epsilon(20) == explorer.epsilon(1000) == pytest.approx(0.05)
    # unset, the end is a tenth of epsilon: a smaller epsilon (none at all) is no error
    assert make_explorer(ExploreConfig(epsilon=0.02)).epsilon(20) == pytest.approx(0.002)
    assert make_explorer(ExploreConfig(epsilon=0.0)).epsilon(5) == 0.0


def test_the_controller_explores_with_each_episodes_epsilon():
    c = RunConfig()
    c = dataclasses.replace(
        c, run=dataclasses.replace(c.run, episodes=4, eval_episodes=0),
        centre=dataclasses.replace(c.centre, steps_per_episode=3),
        explore=ExploreConfig(epsilon=0.6, epsilon_min=0.0, decay_episodes=3))
    with build(c) as run:
        run.execute()
        assert [e.explore_p for e in run.results] == pytest.approx([0.6, 0.4, 0.2, 0.0])


def test_choose_says_whether_the_action_was_random():
    policy = make_learner("wirefit", 2, 2, seed=0).snapshot()
    explorer = make_explorer(ExploreConfig(epsilon=0.5))
    rng = np.random.default_rng(3)
    flags = []
    for _ in range(200):
        choice = explorer.choose(policy, STATE, rng)
        assert choice.p == 0.5
        greedy = np.array_equal(choice.action, policy.greedy(STATE))
        assert choice.random is not greedy  # a Gaussian draw never lands on the greedy action
        flags.append(choice.random)
    assert 60 < sum(flags) < 140
    assert make_explorer(ExploreConfig(mode="none")).choose(policy, STATE, rng).random is False
