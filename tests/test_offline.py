"""The offline parameter test and annealing, unit by unit: hand-computed guessing lines and
crossings, split determinism, the Metropolis rule, neighbours, resumable annealing, the
parameter space and parameter files, and the learners' batch predictions."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

from robotctl.common import seeding
from robotctl.errors import ConfigError
from robotctl.learners import Experience, make_learner
from robotctl.learners.wirefit import WireFitConfig
from robotctl.offline import paramtest
from robotctl.offline.annealing import Schedule, accept, anneal, best, neighbour
from robotctl.offline.data import Transitions
from robotctl.offline.space import (
    SPACES,
    default_params,
    index_state,
    learner_config,
    params_of,
    read_params,
)
from robotctl.offline.sweep import Sweep
from robotctl.sweeps.executors import LocalExecutor


def test_guess_error_is_the_mean_absolute_deviation_from_the_median():
    # median -0.2; |−0.1+0.2| + 0 + |−0.6+0.2| = 0.1 + 0 + 0.4, over 3
    assert paramtest.guess_error(np.array([-0.1, -0.2, -0.6])) == pytest.approx(0.5 / 3)
    # even count: numpy's median is the midpoint (-0.25); any point between the middle two is
    # as good for the absolute error: 0.15 + 0.05 + 0.05 + 0.35 over 4
    assert paramtest.guess_error(np.array([-0.1, -0.2, -0.3, -0.6])) == pytest.approx(0.15)
    assert paramtest.guess_error(np.array([-0.4, -0.4])) == 0.0


def test_crossing_is_the_first_point_strictly_below_the_line():
    points = np.array([10, 20, 30, 40])
    assert paramtest.crossing(points, np.array([0.5, 0.3, 0.1, 0.05]), 0.2) == 30
    assert paramtest.crossing(points, np.array([0.5, 0.2, 0.3, 0.1]), 0.2) == 40  # equal: no
    assert paramtest.crossing(points, np.array([0.5, 0.4, 0.3, 0.25]), 0.2) is None
    assert paramtest.crossing(points, np.array([0.1, 0.4, 0.3, 0.25]), 0.2) == 10


def test_curve_and_tail_points():
    assert paramtest.curve_points(10, 3).tolist() == [3, 6, 9, 10]
    assert paramtest.curve_points(9, 3).tolist() == [3, 6, 9]
    assert paramtest.curve_points(4).tolist() == [1, 2, 3, 4]
    tail = paramtest.tail_points(1800)
    assert (tail[0], tail[-1], len(tail)) == (1621, 1800, 180)
    assert paramtest.tail_points(5).tolist() == [5]
    assert paramtest.n_train_of(2000) == 1800


def test_split_is_90_10_disjoint_and_a_function_of_seed_and_repeat_only():
    train, test = paramtest.split(2000, 7, 3)
    assert (len(train), len(test)) == (1800, 200)
    assert sorted(np.concatenate([train, test]).tolist()) == list(range(2000))
    again = paramtest.split(2000, 7, 3)
    assert np.array_equal(train, again[0]) and np.array_equal(test, again[1])
    assert not np.array_equal(test, paramtest.split(2000, 7, 4)[1])
    assert not np.array_equal(test, paramtest.split(2000, 8, 3)[1])
    assert np.all(np.diff(test) > 0)  # sorted test rows; training rows in presentation order
    assert len(paramtest.split(5, 0, 0)[1]) == 1


def toy(n: int = 60, seed: int = 0) -> Transitions:
    """The reward is minus the next state's distance from the centre, as in the centre task."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(0.2, 0.8, (n, 2))
    a = rng.uniform(-1, 1, (n, 2))
    s2 = np.clip(s + 0.1 * a, 0, 1)
    r = -np.hypot(s2[:, 0] - 0.5, s2[:, 1] - 0.5)
    return Transitions(s, a, r, s2, np.zeros(n, bool))


def test_a_repeat_scores_the_test_set_with_the_learners_predictions():
    data = toy()
    train, test = paramtest.split(len(data), 3, 1)
    task = paramtest.Repeat(data, "raster", {"state_raster": 2, "action_raster": 2, "lr": 1.0},
                            3, 1, (1, 5, len(train)))
    result = paramtest.run_repeat(task)
    # by hand: the same learner, trained on the same rows in the same order
    learner = make_learner("raster", 2, 2, learner_config("raster", task.params),
                           seed=seeding.integer(3, "learner", 1))
    errors = []
    for k, i in enumerate(train, start=1):
        learner.learn(Experience(data.state[i], data.action[i], data.reward[i],
                                 data.next_state[i], False))
        if k in task.points:
            q = learner.snapshot().values(data.state[test], data.action[test])
            errors.append(np.mean(np.abs(q - data.reward[test])))
    assert result.errors.tolist() == errors
    assert result.guess == paramtest.guess_error(data.reward[test])


def test_summary_of_repeats_by_hand():
    points = np.array([1, 2, 3, 4, 5, 6, 7, 8, 9, 10])
    a = paramtest.RepeatResult(0, np.linspace(1.0, 0.1, 10), 0.5)
    b = paramtest.RepeatResult(1, np.linspace(0.8, 0.0, 10), 0.3)
    s = paramtest.summarise(points, [a, b])
    assert s["guess_error"] == pytest.approx(0.4)
    assert s["guess_var"] == pytest.approx(0.01)
    assert s["curve_mean"][0] == pytest.approx(0.9) and s["curve_var"][0] == pytest.approx(0.01)
    # means: 0.9, 0.8, ... ; first below 0.4 is 0.3500 at point 7 (0.9 - 6 * 0.0944)
    mean = (np.linspace(1.0, 0.1, 10) + np.linspace(0.8, 0.0, 10)) / 2
    assert s["crossing_sample"] == int(points[np.argmax(mean < 0.4)]) == 7
    assert s["tail_error"] == pytest.approx((0.1 + 0.0) / 2)  # the last 10%: point 10


def test_metropolis_rule():
    assert accept(0.1, 0.2, 0.0, 0.99)  # downhill always
    assert accept(0.2, 0.2, 0.0, 0.99)  # level always
    # uphill by 0.1 at T 0.1: probability exp(-1) = 0.3679
    assert accept(0.3, 0.2, 0.1, 0.3678) and not accept(0.3, 0.2, 0.1, 0.3680)
    assert not accept(0.3, 0.2, 0.0, 0.0)


def test_schedule_is_geometric_and_relative_to_the_scale():
    s = Schedule(5, t0=0.1, t_end=0.001)
    temps = [s.temperature(i, 2.0) for i in range(1, 6)]
    assert temps[0] == pytest.approx(0.2) and temps[-1] == pytest.approx(0.002)
    ratios = np.array(temps[1:]) / np.array(temps[:-1])
    assert np.allclose(ratios, ratios[0])
    with pytest.raises(ValueError):
        Schedule(0)
    with pytest.raises(ValueError):
        Schedule(3, t0=0.01, t_end=0.1)


def test_a_neighbour_moves_one_parameter_to_an_adjacent_value():
    sizes = {"a": 3, "b": 1, "c": 5}
    rng = np.random.default_rng(0)
    seen = set()
    for _ in range(300):
        state = {"a": int(rng.integers(3)), "b": 0, "c": int(rng.integers(5))}
        new = neighbour(state, sizes, rng)
        moved = [k for k in state if new[k] != state[k]]
        assert len(moved) == 1 and moved[0] != "b"  # a one-value list never moves
        k = moved[0]
        assert abs(new[k] - state[k]) == 1 and 0 <= new[k] < sizes[k]
        seen.add((k, new[k] - state[k]))
    assert seen == {("a", 1), ("a", -1), ("c", 1), ("c", -1)}


def bowl(calls: list):
    """An energy with its minimum at raster (state_raster 4, action_raster 3, lr 0.5)."""
    def energy(params):
        calls.append(params)
        return (abs(math.log(params["state_raster"] / 4)) + abs(math.log(params["action_raster"]
                / 3)) + abs(math.log(params["lr"] / 0.5)))
    return energy


def test_annealing_improves_caches_and_resumes_to_the_same_history():
    calls: list = []
    schedule = Schedule(40, t0=0.2, t_end=0.001)
    whole = anneal("raster", bowl(calls), schedule, 5, default_params("raster"))
    assert len(whole) == 41 and whole[0]["params"] == default_params("raster")
    assert best(whole)["energy"] < whole[0]["energy"]
    assert len(calls) == sum(not e["cached"] for e in whole)  # each state computed once
    assert len({json.dumps(c, sort_keys=True) for c in calls}) == len(calls)
    assert any(e["cached"] for e in whole)
    for before, e in zip(whole, whole[1:], strict=False):
        expected = e["energy"] if e["accepted"] else before["current_energy"]
        assert e["current_energy"] == expected
        assert e["best_energy"] == min(x["energy"] for x in whole[: e["iteration"] + 1])
    # an uphill move is taken now and then, at the temperature of its iteration
    assert any(e["accepted"] and e["energy"] > b["current_energy"]
               for b, e in zip(whole, whole[1:], strict=False))

    calls2: list = []
    resumed = anneal("raster", bowl(calls2), schedule, 5, default_params("raster"),
                     history=json.loads(json.dumps(whole[:17])))
    assert resumed == whole
    assert len(calls2) == sum(not e["cached"] for e in whole[17:])
    other = anneal("raster", bowl([]), schedule, 6, default_params("raster"))
    assert [e["params"] for e in other] != [e["params"] for e in whole]


def test_default_params_are_the_config_defaults_and_on_every_list():
    for learner, params in SPACES.items():
        defaults = default_params(learner)
        assert params_of(learner, index_state(learner, defaults)) == defaults
        assert len({p.name for p in params}) == len(params)
    assert default_params("wirefit") == {"neurons": 32, "nn_lr": 0.002, "momentum": 0.9,
                                         "backprop_iters": 1, "wires": 8, "excitation": 128}
    assert default_params("raster") == {"state_raster": 10, "action_raster": 5, "lr": 0.3}


def test_params_map_onto_the_configs_with_the_discount_held_at_zero():
    cfg = learner_config("wirefit", {"neurons": 16, "nn_lr": 0.02, "wires": 4,
                                     "excitation": 0, "backprop_iters": 2})
    assert (cfg.hidden, cfg.lr, cfg.n_wires, cfg.replay, cfg.backprop_iters) == (
        (16, 16), 0.02, 4, 0, 2)
    assert (cfg.gamma, cfg.target) == (0.0, "q")
    cfg = learner_config("raster", {"state_raster": 4, "action_raster": 3, "lr": 0.5})
    assert (cfg.state_bins, cfg.action_bins, cfg.alpha, cfg.gamma) == ((4,), (3,), 0.5, 0.0)


@pytest.mark.parametrize("text, match", [
    ('{"neurons": 16, "hidden_layers": 2}', r"p\.json: hidden_layers: unknown parameter"),
    ('{"neurons": "many"}', r"p\.json: neurons: expected an integer, got 'many'"),
    ('{"neurons": 2.5}', r"p\.json: neurons: expected an integer"),
    ('{"nn_lr": -1}', r"p\.json: lr: .*-1"),
    ('[1, 2]', r"p\.json: expected a table of parameters"),
    ('{"neurons": 16', r"p\.json: not valid JSON"),
])
def test_a_bad_parameter_file_is_one_error_naming_the_file_and_key(tmp_path, text, match):
    path = tmp_path / "p.json"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match) as e:
        read_params(path, "wirefit")
    assert "\n" not in str(e.value)


def test_parameter_files_in_toml_json_and_tune_output(tmp_path):
    (tmp_path / "p.toml").write_text("state_raster = 4\nlr = 0.5\n")
    assert read_params(tmp_path / "p.toml", "raster") == {"state_raster": 4, "lr": 0.5}
    (tmp_path / "t.json").write_text(json.dumps({
        "learner": "raster", "best_params": {"action_raster": 3}, "history": []}))
    assert read_params(tmp_path / "t.json", "raster") == {"action_raster": 3}
    with pytest.raises(ConfigError, match="tuned for 'raster', not 'wirefit'"):
        read_params(tmp_path / "t.json", "wirefit")
    with pytest.raises(ConfigError, match="no such parameter file"):
        read_params(tmp_path / "missing.json", "raster")


@pytest.mark.parametrize("kind", ["wirefit", "raster", "random"])
def test_batch_values_equal_per_state_q_values(kind):
    learner = make_learner(kind, 2, 2, seed=1)
    data = toy(30)
    for i in range(20):
        learner.learn(Experience(data.state[i], data.action[i], data.reward[i],
                                 data.next_state[i], False))
    policy = learner.snapshot()
    batch = policy.values(data.state, data.action)
    single = [policy.q_values(s, a[None])[0] for s, a in zip(data.state, data.action,
                                                             strict=True)]
    assert batch.shape == (30,)
    assert np.allclose(batch, single, rtol=1e-12, atol=1e-12)


def test_backprop_iters_repeats_each_update():
    data = toy(5)
    counts = []
    for iters in (1, 3):
        learner = make_learner("wirefit", 2, 2, WireFitConfig(replay=20, batch_size=8,
                                                              backprop_iters=iters))
        for i in range(5):
            learner.learn(Experience(data.state[i], data.action[i], data.reward[i],
                                     data.next_state[i], False))
        counts.append(learner.updates)
    assert counts == [5, 15]  # one chunk per sample while replay holds < 8 rows
    with pytest.raises(ConfigError, match="backprop_iters"):
        WireFitConfig(backprop_iters=0)


def test_sweep_on_local_processes_equals_one_process():
    data = toy(80)
    results = []
    for workers in (1, 2):
        sweep = Sweep(data, "raster", Schedule(4), repeats=3, seed=2)
        with LocalExecutor(workers) as executor:
            sweep.run(executor)
        results.append(sweep.result())
    assert results[0] == results[1]
    assert results[0]["evaluated_states"] == results[0]["evaluated_states"] >= 2


def test_local_workers_run_one_blas_thread_and_keep_the_order():
    with LocalExecutor(2) as executor:
        assert executor.map(os.getenv, ["OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"]) == ["1", "1"]
        done = []
        assert executor.map(abs, [-3, 2, -1], done.append) == [3, 2, 1]
        assert sorted(done) == [1, 2, 3]
    assert "closed" in repr(executor)
