"""The growing RBF Q-learner: update, creation, selection with q = 1 and Q-max on hand-computed
cases; checkpoints; a smoke run on the obstacle task."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robotctl.errors import ConfigError
from robotctl.learners import Experience, RBFConfig, load_checkpoint, make_learner
from robotctl.learners.rbf import RBFLearner
from robotctl.runs.build import build
from robotctl.runs.config import RunConfig, RunSpec
from robotctl.tasks import ObstacleConfig


def one_unit(w_s=(0.0, 0.0), w_q=0.2, w_a=0.5) -> RBFLearner:
    learner = RBFLearner(2, 1)
    learner.w_s, learner.w_q, learner.w_a = np.array([w_s]), np.array([w_q]), np.array([w_a])
    return learner


def learn(learner, s, a, r, s2=(0.0, 0.0), done=False):
    learner.learn(Experience(np.array(s), np.array([a]), r, np.array(s2), done))


def test_greedy_is_an_argmax_even_where_no_unit_accepts_the_state():
    p = RBFLearner(2, 1, seed=3).snapshot()
    assert p.greedy(np.zeros(2)) == pytest.approx([0.0]), "no unit: straight on"
    # two units far from (3, 3): neither accepts (activation ~ exp(-18 / 0.16)), the one
    # select prefers (nearer) still gives its action, the same every time
    far = one_unit(w_s=(2.0, 2.0), w_q=0.5, w_a=0.9)
    far.w_s = np.vstack([far.w_s, [[-2.0, -2.0]]])
    far.w_q, far.w_a = np.append(far.w_q, 0.5), np.append(far.w_a, 0.1)
    p = far.snapshot()
    assert not p.familiar(np.array([3.0, 3.0]))
    assert [p.greedy(np.array([3.0, 3.0]))[0] for _ in range(5)] == pytest.approx([0.8] * 5)
    assert p.greedy(np.array([-3.0, -3.0])) == pytest.approx([-0.8])


def test_an_unfamiliar_situation_gets_the_select_unit():
    learner = RBFLearner(2, 1, seed=3)
    p = learner.snapshot()
    assert p.q_max(np.zeros(2)) == 0.0
    # select adds {s, 0, a}; the update finds it (y = 1): Qmax(s' = 0) = 0 (the only unit)
    learn(learner, (0.2, 0.4), 0.6, 1.0)
    assert learner.units == 1
    assert learner.w_s[0] == pytest.approx([0.2, 0.4])
    assert learner.w_q[0] == pytest.approx(0.5 * 1.0)
    assert learner.w_a[0] == pytest.approx(0.8)  # (0.6 + 1) / 2


def test_a_penalised_action_in_a_new_situation_is_pushed_to_the_opposite():
    learner = one_unit()
    # select at (0.6, 0): exp(-(0.36 + 0.4^2) / 0.16) = 0.039 <= 0.1: unit {s, 0, 0.6} added;
    # Qmax(s' = 0): the old unit (exp(-(0 + 0.16) / 0.16) = 0.37) -> 0.2
    learn(learner, (0.6, 0.0), 0.2, -1.0)
    assert learner.units == 2
    assert learner.w_s[1] == pytest.approx([0.6, 0.0])
    assert learner.w_q[1] == pytest.approx(0.5 * (-1.0 + 0.5 * 0.2))
    assert learner.w_a[1] == pytest.approx(0.6 + 0.2 * ((1 - 0.6) - 0.6))
    assert learner.w_q[0] == 0.2, "the old unit is left alone"


def test_a_unit_with_q_minus_one_never_accepts_under_select():
    learner = one_unit(w_q=-1.0, w_a=0.9)
    # exp(-(0 + 1) / 0.16) = 0.002 on the unit itself
    assert not learner.snapshot().familiar(np.zeros(2))
    assert not one_unit(w_q=-0.6).snapshot().familiar(np.zeros(2))  # exp(-0.64 / 0.16) = 0.018
    assert one_unit(w_q=0.2).snapshot().familiar(np.zeros(2))  # exp(-0.16 / 0.16) = 0.37
# one unit {w_s 0, w_q 0.2, w_a 0.5}; s = (0.1, 0), env action 0.2 = 0.6 in [0, 1]:
# y = exp(-(0.01 + 0.01) / 0.16) = 0.88 > 0.1; Qmax(s' = 0) = 0.2 (the only unit)
@pytest.mark.parametrize("r, done, w_q, w_a", [
    (1.0, False, 0.2 + 0.5 * (1 + 0.5 * 0.2 - 0.2), 0.5 + 0.2 * (0.6 - 0.5)),
    (-1.0, False, 0.2 + 0.5 * (-1 + 0.5 * 0.2 - 0.2), 0.5 + 0.2 * ((1 - 0.6) - 0.5)),
    (0.0, False, 0.2 + 0.5 * (0 + 0.5 * 0.2 - 0.2), 0.5),
    (1.0, True, 0.2 + 0.5 * (1 - 0.2), 0.5 + 0.2 * (0.6 - 0.5)),
])
def test_update_of_the_matching_unit(r, done, w_q, w_a):
    learner = one_unit()
    learn(learner, (0.1, 0.0), 0.2, r, done=done)
    assert learner.units == 1
    assert learner.w_q[0] == pytest.approx(w_q)
    assert learner.w_a[0] == pytest.approx(w_a)
    assert learner.w_s[0] == pytest.approx([0.01 * 0.1, 0.0])


def test_an_action_no_unit_accepts_gets_a_new_unit_with_the_reward_as_q():
    learner = one_unit(w_q=1.0, w_a=0.0)  # select at 0: y = 1, familiar
    # update: action 1 (env 1): exp(-(0 + 1) / 0.16) = 0.002 <= 0.1
    learn(learner, (0.0, 0.0), 1.0, -1.0)
    assert learner.units == 2
    assert (learner.w_q[1], learner.w_a[1]) == pytest.approx((-1.0, 1.0))
    assert learner.w_q[0] == 1.0, "the old unit is left alone"
    learner = one_unit(w_q=1.0, w_a=0.0)
    learn(learner, (0.0, 0.0), -0.2, -1.0)  # action 0.4: exp(-0.16 / 0.16) = 0.37
    assert learner.units == 1


def test_max_units_caps_the_growth():
    learner = RBFLearner(2, 1, RBFConfig(max_units=1))
    learn(learner, (0.0, 0.0), 0.0, 1.0)
    learn(learner, (5.0, 5.0), 0.0, 1.0)
    assert learner.units == 1


def test_selection_asks_for_q_one():
    # A sits on the state with Q 0: 0 + (1/2)^2 = 0.25; B is 0.2 away (squared) with Q 1: 0.2
    learner = RBFLearner(2, 1)
    learner.w_s = np.array([[0.0, 0.0], [math.sqrt(0.2), 0.0]])
    learner.w_q, learner.w_a = np.array([0.0, 1.0]), np.array([0.1, 0.9])
    p = learner.snapshot()
    assert p.greedy(np.zeros(2)) == pytest.approx([0.8])
    assert p.q_max(np.zeros(2)) == 1.0
    # Q of an action comes from the unit matching (state, action)
    assert p.q_values(np.zeros(2), np.array([[-0.8], [0.8]])) == pytest.approx([0.0, 1.0])
    assert p.values(np.zeros((2, 2)), np.array([[-0.8], [0.8]])) == pytest.approx([0.0, 1.0])


def test_snapshots_are_frozen_and_checkpoints_round_trip(tmp_path):
    learner = one_unit()
    p = learner.snapshot()
    learn(learner, (0.1, 0.0), 0.2, 1.0)
    assert p.w_q[0] == 0.2
    learner.save(tmp_path / "c.npz")
    back = load_checkpoint(tmp_path / "c.npz")
    assert back.kind == "rbf" and np.array_equal(back.w_q, learner.w_q)
    assert np.array_equal(back.w_s, learner.w_s) and np.array_equal(back.w_a, learner.w_a)


def test_a_vector_action_is_learned_per_component():
    learner = make_learner("rbf", state_dim=2, action_dim=2)
    assert learner.snapshot().greedy(np.zeros(2)).shape == (2,)
    learner.learn(Experience(np.zeros(2), np.array([0.6, -0.2]), 1.0, np.zeros(2)))
    assert learner.w_a.shape == (1, 2) and learner.w_a[0] == pytest.approx([0.8, 0.4])
    # (0.7, 0.3) in [0, 1]: y = exp(-(0.01 + 0.01) / 0.16) > 0.1; pushed to the opposite (0.3, 0.7)
    learner.learn(Experience(np.zeros(2), np.array([0.4, -0.4]), -1.0, np.zeros(2)))
    assert learner.units == 1
    assert learner.w_a[0] == pytest.approx([0.8 + 0.2 * (0.3 - 0.8), 0.4 + 0.2 * (0.7 - 0.4)])
    p = learner.snapshot()
    assert p.greedy(np.zeros(2)) == pytest.approx(2 * learner.w_a[0] - 1)
    assert p.q_values(np.zeros(2), np.array([[0.4, -0.2], [-5.0, 5.0]])) == pytest.approx(
        [learner.w_q[0]] * 2)  # the only unit matches any action


def test_sane_constants():
    for field, value in (("sigma", 0.0), ("accept", 1.0), ("eta_q", 0.0), ("gamma", 1.5)):
        with pytest.raises(ConfigError, match=f"^{field}: expected"):
            RBFConfig(**{field: value})


def test_rbf_learns_the_obstacle_task_through_build():
    config = RunConfig(run=RunSpec(task="obstacle", learner="rbf", episodes=2, eval_episodes=1),
                       obstacle=ObstacleConfig(steps_per_episode=20))
    with build(config) as r:
        summary = r.execute()
        assert r.learner.units >= 1
    assert [e["steps"] for e in summary["episodes"]] == [20, 20]
    assert summary["experiences_learned"] == 40
