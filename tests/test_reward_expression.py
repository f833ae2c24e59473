"""RF expressions: the parser (valid and invalid), estimator values on known readings, priority,
monotonic directions, and the config loader's errors (file, line, key, what was expected)."""

from __future__ import annotations

import numpy as np
import pytest

from robotctl.errors import ConfigError
from robotctl.reward.expression import EstimatorSpec, RewardConfig, compile_reward
from robotctl.runs.config import load_config, with_line

IR = EstimatorSpec(sensor="ir")


def rf(positive="", negative="", priority="positive", **estimators):
    return RewardConfig(positive=positive, negative=negative, priority=priority,
                        estimators=estimators or {"g": IR},
                        parameters={"a": 0.5, "b": 1.0})


CUR = {"ir": np.array([0.1, 0.4, 0.0, 0.2, 0.0, 0.0, 0.3, 0.5])}
PREV = {"ir": np.array([0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.3, 0.2])}


@pytest.mark.parametrize("spec, current, with_previous", [
    (EstimatorSpec("ir"), 1.5, 1.5),
    (EstimatorSpec("ir", weights=(1, 1, 1, 1, 1, 1, 2, 2)), 2.3, 2.3),
    (EstimatorSpec("ir", index=(0, 1, 2, 3, 4, 5)), 0.7, 0.7),
    (EstimatorSpec("ir", kind="maximum"), 0.5, 0.5),
    (EstimatorSpec("ir", kind="minimum", index=(0, 1, 3)), 0.1, 0.1),
    (EstimatorSpec("ir", kind="maximum", index=(6, 7), weights=(2, 1)), 0.6, 0.6),
    # differences: current minus previous, 0 without a previous reading
    (EstimatorSpec("ir", difference=True), 0.0, 1.5 - 1.0),
    (EstimatorSpec("ir", index=(1,), difference=True), 0.0, -0.1),
    (EstimatorSpec("ir", index=(1,), difference=True, absolute=True), 0.0, 0.1),
    (EstimatorSpec("ir", kind="maximum", difference=True), 0.0, 0.5 - 0.5),
])
def test_estimator_values_on_known_readings(spec, current, with_previous):
    f = compile_reward(RewardConfig(positive="g < 1", estimators={"g": spec}))
    assert f.values(CUR)["g"] == pytest.approx(current)
    assert f.values(CUR, PREV)["g"] == pytest.approx(with_previous)


@pytest.mark.parametrize("positive, negative, g, reward", [
    ("g < a", "", 0.4, 1.0), ("g < a", "", 0.6, 0.0),
    ("", "g > b", 1.5, -1.0), ("g <= 0.5", "g >= 0.5", 0.5, 1.0),  # c+ has priority
    ("not g > a", "", 0.4, 1.0), ("not (g > a)", "", 0.6, 0.0),
    ("g > a and g < b", "g >= b or g = 0", 0.7, 1.0),
    ("g > a and g < b", "g >= b or g = 0", 0.0, -1.0),
    ("g > a and g < b", "g >= b or g = 0", 0.2, 0.0),
    ("g < a or g > b and g < 0", "", 2.0, 0.0),  # and binds tighter than or
    ("(g < a or g > b) and not g < 0", "", 2.0, 1.0),
])
def test_lists_and_operators(positive, negative, g, reward):
    f = compile_reward(rf(positive, negative))
    assert f.reward({"ir": np.array([g])}) == reward


def test_priority_negative_makes_the_penalty_win():
    both = {"ir": np.array([0.5])}
    assert compile_reward(rf("g <= 0.5", "g >= 0.5")).reward(both) == 1.0
    assert compile_reward(rf("g <= 0.5", "g >= 0.5", "negative")).reward(both) == -1.0


def test_parameters_change_in_place_without_reparsing():
    f = compile_reward(rf("g < a"))
    x = {"ir": np.array([0.7])}
    assert f.reward(x) == 0.0
    f.set(a=0.8)
    assert f.reward(x) == 1.0
    with pytest.raises(ConfigError, match="no parameter 'z'"):
        f.set(z=1.0)


@pytest.mark.parametrize("positive, negative, parameter, direction", [
    ("g < a", "g > b", "a", 1), ("g < a", "g > b", "b", -1),
    ("g > a", "g <= b", "a", -1), ("g > a", "g <= b", "b", 1),
    ("not g < a", "", "a", -1), ("not (g > a or g > 2)", "", "a", 1),
])
def test_monotonic_direction_of_each_parameter(positive, negative, parameter, direction):
    assert compile_reward(rf(positive, negative)).direction(parameter) == direction


@pytest.mark.parametrize("positive, negative, parameter", [
    ("g = a", "", "a"), ("g < a and g > a", "", "a"), ("g < a", "g < a", "a"), ("g < 1", "", "a"),
])
def test_non_monotonic_parameters_are_refused(positive, negative, parameter):
    with pytest.raises(ConfigError, match=f"parameters.{parameter}"):
        compile_reward(rf(positive, negative)).direction(parameter)


@pytest.mark.parametrize("positive, match", [
    ("g <", "positive: column 4: expected a number or a parameter"),
    ("g < c", "positive: column 5: expected a number or a parameter of reward.parameters "
              "\\(a, b\\), got 'c'"),
    ("h < a", "positive: column 1: expected an estimator of reward.estimators \\(g\\)"),
    ("g a", "positive: column 3: expected an operator"),
    ("g < a and", "positive: column 10: expected an estimator"),
    ("(g < a", "positive: column 7: expected '\\)'"),
    ("g < a b", "positive: column 7: expected 'and', 'or' or the end, got 'b'"),
    ("g ! a", "positive: column 3: unexpected '! a'"),
    ("g < a or not", "positive: column 13: expected an estimator"),
])
def test_parser_errors_name_the_key_column_and_expectation(positive, match):
    with pytest.raises(ConfigError, match=f"^{match}"):
        rf(positive)


def test_with_line_leaves_messages_without_a_known_key_alone():
    assert with_line("f: nothing here", "f", "[run]\nseed = 1\n") == "f: nothing here"
    assert with_line("f: run.seed: bad", "f", "[run]\nseed = 1\n") == "f: line 2: run.seed: bad"
def test_config_errors_of_the_reward_table_name_file_line_and_key(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text('[run]\nseed = 1\n\n[obstacle.reward]\npriority = "positive"\n'
                    'positive = "rho < theta_x"\n')
    with pytest.raises(ConfigError, match=(
            f"^{path}: line 6: obstacle.reward.positive: column 1: expected an estimator")):
        load_config(path)
    path.write_text('[obstacle.reward.estimators]\nrho = { sensor = "ir", kind = "median" }\n')
    with pytest.raises(ConfigError, match=(
            f"^{path}: line 2: obstacle.reward.estimators.rho.kind: expected one of integral")):
        load_config(path)
    path.write_text('[obstacle.reward.parameters]\ntheta = "high"\n')
    with pytest.raises(ConfigError, match=(
            f"^{path}: line 2: obstacle.reward.parameters.theta: expected a number")):
        load_config(path)


def test_a_reward_table_loads_into_the_task_config(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text('[obstacle.reward]\nnegative = "front > theta"\n'
                    '[obstacle.reward.estimators]\nfront = { sensor = "ir", kind = "maximum", '
                    'index = [0, 1, 2, 3, 4, 5] }\n[obstacle.reward.parameters]\ntheta = 0.9\n')
    reward = load_config(path).obstacle.reward
    f = compile_reward(reward)
    assert f.reward({"ir": np.array([0, 0, 0.95, 0, 0, 0, 1, 1])}) == -1.0
    assert f.reward({"ir": np.array([0, 0, 0.5, 0, 0, 0, 1, 1])}) == 0.0


@pytest.mark.parametrize("spec, expected", [
    (EstimatorSpec("ir", kind="maximum"), (0.0, 1.0)),
    (EstimatorSpec("ir", kind="maximum", difference=True), (-1.0, 1.0)),
    (EstimatorSpec("ir", weights=(1, 1, 1, 1, 1, 1, 2, 2)), (0.0, 10.0)),
    (EstimatorSpec("ir", weights=(1, 1, 1, 1, 1, 1, 2, 2), difference=True), (-10.0, 10.0)),
    (EstimatorSpec("ir", index=(5,), difference=True, absolute=True), (0.0, 1.0)),
    (EstimatorSpec("ir", kind="minimum", index=(0, 1), weights=(2, -1)), (-1.0, 0.0)),
    (EstimatorSpec("ir"), (0.0, 8.0)),
])
def test_an_estimators_range_for_readings_in_zero_one(spec, expected):
    f = compile_reward(rf("g < a", "h > b", g=spec, h=IR))
    assert f.estimators["g"].range(0.0, 1.0, 8) == pytest.approx(expected)
    assert f.range("a", 0.0, 1.0, 8) == pytest.approx(expected)
    assert f.range("b", 0.0, 1.0, 8) == pytest.approx((0.0, 8.0))
    with pytest.raises(ConfigError, match="used in no constraint"):
        compile_reward(rf("g < a", g=spec)).range("b", 0.0, 1.0, 8)
