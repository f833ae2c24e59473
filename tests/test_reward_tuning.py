"""RF tuning: the analytic solution (the seed's arm example and measured proportions), and UPA's
update signs for both monotonic directions, step shrinking, stop rule and Dynamic-UPA."""

from __future__ import annotations

import json

import numpy as np
import pytest

from robotctl.errors import ConfigError
from robotctl.experiments.arm_bounds import ARM_RF, analytic_parameters
from robotctl.reward.expression import EstimatorSpec, RewardConfig, compile_reward
from robotctl.reward.tuning import UPA, UPAConfig, analytic_threshold
from sim_backend.arm import PlanarArm


def test_analytic_gives_the_seeds_arm_parameters():
    theta_plus, theta_minus = analytic_parameters(0.3, 1 / 3, 1 / 3)
    assert theta_plus == pytest.approx(0.2) and theta_minus == pytest.approx(0.1)


def test_analytic_parameters_give_the_target_proportions_under_random_exploration():
    theta_plus, theta_minus = analytic_parameters(0.3, 1 / 3, 1 / 3)
    f = compile_reward(ARM_RF)
    f.set(theta_plus=theta_plus, theta_minus=theta_minus)
    arm, rng, rewards = PlanarArm(), np.random.default_rng(0), []
    while len(rewards) < 2000:  # moves in the hot region, as in the seed
        arm.place(arm.random_configuration(rng))
        if arm.in_hot_region(0.3):
            rewards.append(f.reward({"bounds": arm.bound_distances()}))
    r = np.array(rewards)
    for observed in ((r > 0).mean(), (r < 0).mean(), (r == 0).mean()):
        assert observed == pytest.approx(1 / 3, abs=0.05)


def test_analytic_refuses_a_count_that_does_not_depend_on_the_parameter():
    with pytest.raises(ConfigError, match="does not depend"):
        analytic_threshold(0.0, 1.0, 0.3, 100)


def run_upa(positive, negative, *, seed=0, stop=True, iterations=2000):
    """UPA on an estimator uniform over [0, 1]; returns the tuner and the final parameters."""
    f = compile_reward(RewardConfig(positive=positive, negative=negative,
                                    estimators={"g": EstimatorSpec("x")},
                                    parameters={"tp": 0.5, "tm": 0.5}))
    upa = UPA(UPAConfig(p_plus=0.3, p_minus=0.3, max_iterations=2000),
              theta_plus=0.5, theta_minus=0.5,
              direction_plus=f.direction("tp"), direction_minus=f.direction("tm"), stop=stop)
    rng = np.random.default_rng(seed)
    for _ in range(iterations):
        if upa.done:
            break
        upa.update(f.reward({"x": rng.random(1)}))
        f.set(tp=upa.theta_plus, tm=upa.theta_minus)
    return upa


@pytest.mark.parametrize("positive, negative, theta_plus, theta_minus", [
    ("g < tp", "g > tm", 0.3, 0.7),   # c+ increasing, c- decreasing in theta (the seed's class)
    ("g > tp", "g < tm", 0.7, 0.3),   # both directions flipped
    ("not g >= tp", "not g <= tm", 0.3, 0.7),
])
def test_upa_moves_each_parameter_the_way_its_constraint_needs(
        positive, negative, theta_plus, theta_minus):
    upa = run_upa(positive, negative)
    assert upa.converged and upa.iterations < 2000
    n_plus, n_minus = upa.checked()
    assert abs(n_plus - 0.3) < 0.05 and abs(n_minus - 0.3) < 0.05
    assert upa.theta_plus == pytest.approx(theta_plus, abs=0.12)
    assert upa.theta_minus == pytest.approx(theta_minus, abs=0.12)


def test_one_update_step_has_the_seeds_signs():
    cfg = UPAConfig(p_plus=0.3, p_minus=0.3, step=0.1, window=4)
    # c+ increasing (+1), c- decreasing (-1): a reward makes n+ = 1 > p+: theta+ falls;
    # n- = 0 < p-: theta- falls too (more penalties when g > theta- has a lower theta-)
    upa = UPA(cfg, theta_plus=0.5, theta_minus=0.5, direction_plus=1, direction_minus=-1)
    upa.update(1.0)
    assert (upa.theta_plus, upa.theta_minus) == pytest.approx((0.4, 0.4))
    flipped = UPA(cfg, theta_plus=0.5, theta_minus=0.5, direction_plus=-1, direction_minus=1)
    flipped.update(1.0)
    assert (flipped.theta_plus, flipped.theta_minus) == pytest.approx((0.6, 0.6))


def test_the_step_shrinks_when_the_observer_crosses_its_target():
    cfg = UPAConfig(p_plus=0.5, p_minus=0.0, step=0.1, shrink=0.5, window=1)
    upa = UPA(cfg, theta_plus=0.5, theta_minus=0.5, direction_plus=1, direction_minus=-1)
    upa.update(1.0)          # n+ = 1 above 0.5
    assert upa.step_plus == 0.1
    upa.update(0.0)          # n+ = 0: crossed
    assert upa.step_plus == 0.05
    assert upa.theta_plus == pytest.approx(0.5 - 0.1 + 0.05)


def test_the_step_shrinks_when_the_observer_crosses_through_its_target():
    # a window of 2 can hold exactly p+ = 0.5: above, on the target, then below is a crossing
    cfg = UPAConfig(p_plus=0.5, p_minus=0.0, step=0.1, shrink=0.5, window=2)
    upa = UPA(cfg, theta_plus=0.5, theta_minus=0.5, direction_plus=1, direction_minus=-1)
    for reward, n_plus, step in ((1.0, 1.0, 0.1), (1.0, 1.0, 0.1), (0.0, 0.5, 0.1),
                                 (0.0, 0.0, 0.05), (1.0, 0.5, 0.05), (0.0, 0.5, 0.05),
                                 (0.0, 0.0, 0.05), (1.0, 0.5, 0.05), (1.0, 1.0, 0.025)):
        upa.update(reward)
        assert (upa.observers()[0], upa.step_plus) == (n_plus, step)
    # on the target the parameter stays: 0.5 - 0.1 - 0.1 (above), 0.5 - 0.2 + 0.05 (below),
    # + 0.05 (below), - 0.025 (above)
    assert upa.theta_plus == pytest.approx(0.5 - 0.2 + 0.05 + 0.05 - 0.025)


def test_dynamic_upa_never_stops_and_records_its_trajectory():
    upa = run_upa("g < tp", "g > tm", stop=False, iterations=1000)
    assert not upa.done and upa.iterations == 1000
    assert len(upa.trajectory) == 1000
    last = upa.trajectory[-1]
    assert (last.theta_plus, last.theta_minus) == (upa.theta_plus, upa.theta_minus)
    assert last.observed_plus == upa.observers()[0]


@pytest.mark.parametrize("field, value", [
    ("p_plus", 1.5), ("p_minus", 0.8), ("step", 0.0), ("shrink", 1.0), ("window", 0),
    ("check_window", 0), ("eps", -1.0), ("patience", 0), ("max_iterations", 0),
])
def test_upa_config_ranges(field, value):
    with pytest.raises(ConfigError, match=f"^{field}: expected"):
        UPAConfig(**{field: value})


def test_upa_keeps_each_parameter_in_its_estimators_range():
    cfg = UPAConfig(p_plus=0.5, p_minus=0.5, step=0.3, window=1)
    # never rewarded nor penalised: theta+ rises (g < theta+), theta- falls (g > theta-)
    upa = UPA(cfg, theta_plus=0.5, theta_minus=0.5, direction_plus=1, direction_minus=-1,
              range_plus=(0.0, 0.7), range_minus=(0.4, 1.0))
    upa.update(0.0)
    assert (upa.theta_plus, upa.theta_minus) == pytest.approx((0.7, 0.4))
    upa.update(0.0)
    assert (upa.theta_plus, upa.theta_minus) == pytest.approx((0.7, 0.4))
    free = UPA(cfg, theta_plus=0.5, theta_minus=0.5, direction_plus=1, direction_minus=-1)
    free.update(0.0)
    assert (free.theta_plus, free.theta_minus) == pytest.approx((0.8, 0.2))


@pytest.mark.parametrize("stop, iterations", [(True, 530), (False, 530), (True, 700)])
def test_a_restored_upa_goes_on_exactly_as_the_one_it_was_saved_from(stop, iterations):
    upa = run_upa("g < tp", "g > tm", stop=stop, iterations=iterations)
    assert upa.step_plus < upa.config.step and upa.within > 0, "its steps shrunk, counting"
    assert upa.done == (iterations == 700), "saved mid-way, or stopped (converged)"
    state = json.loads(json.dumps(upa.state()))  # what a checkpoint keeps
    restored = UPA(upa.config, theta_plus=0.5, theta_minus=0.5, direction_plus=1,
                   direction_minus=-1, stop=stop)
    restored.restore(state)
    assert restored.state() == upa.state()
    rng = np.random.default_rng(9)
    for reward in rng.choice([-1.0, 0.0, 1.0], size=600, p=[0.3, 0.4, 0.3]):
        upa.update(reward)
        restored.update(reward)
    assert restored.state() == upa.state() and restored.trajectory == upa.trajectory
    with pytest.raises(KeyError):
        restored.restore({"theta_plus": 0.1})
