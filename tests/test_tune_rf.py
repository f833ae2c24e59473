"""``robotctl tune-rf`` (UPA and analytic) on the simulated Khepera, and ``robotctl sim
--rf-params`` using its file; bad input is one line naming what and where."""

from __future__ import annotations

import json

import pytest

from robotctl.cli import main


def test_upa_writes_the_result_and_sim_runs_with_it(tmp_path, capsys):
    out, cfg = tmp_path / "rf.json", tmp_path / "short.toml"
    cfg.write_text("[obstacle]\nsteps_per_episode = 10\n")
    assert main(["tune-rf", "--task", "obstacle", "--method", "upa", "--seed", "1",
                 "--iterations", "60", "--window", "10", "--check-window", "20",
                 "--config", str(cfg), "--measure", "20", "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    for key in ("theta_plus", "theta_minus", "observed_plus", "observed_minus", "iterations",
                "converged", "parameters", "trajectory", "measured", "reward"):
        assert key in r
    assert r["iterations"] <= 60 and len(r["trajectory"]) == r["iterations"]
    assert r["parameters"] == {"theta_plus": r["theta_plus"], "theta_minus": r["theta_minus"]}
    assert r["reward"]["negative"] == "contact > 0.5 or near > theta_minus"  # CONTACT_RF
    run = tmp_path / "run"
    assert main(["sim", "--task", "obstacle", "--learner", "random", "--episodes", "1",
                 "--eval-episodes", "0", "--seed", "0", "--rf-params", str(out),
                 "--config", str(cfg), "--out", str(run)]) == 0
    summary = json.loads((run / "summary.json").read_text())
    assert summary["config"]["obstacle"]["reward"]["parameters"] == r["parameters"]
    # an RF task has no distance: sim reports its return, the sum of its rewards
    (episode,) = summary["episodes"]
    assert episode["final_distance"] is None and episode["return"] == int(episode["return"])
    assert (f"random: mean return over episodes 1-1: {episode['return']:.4f};"
            in capsys.readouterr().out)


def test_analytic_solves_a_linear_rf_and_measures_it(tmp_path):
    cfg = tmp_path / "wall.toml"
    cfg.write_text('[wall.reward]\npositive = "right > theta_plus"\n'
                   'negative = "right < theta_minus"\n'
                   '[wall.reward.estimators]\nright = { sensor = "ir", index = [5] }\n'
                   '[wall.reward.parameters]\ntheta_plus = 0.5\ntheta_minus = 0.5\n')
    out = tmp_path / "rf.json"
    assert main(["tune-rf", "--task", "wall", "--method", "analytic", "--p-plus", "0.2",
                 "--p-minus", "0.3", "--config", str(cfg), "--measure", "10",
                 "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["theta_plus"] == pytest.approx(0.8) and r["theta_minus"] == pytest.approx(0.3)
    assert r["measured"]["steps"] == 10 and r["observed_plus"] == r["measured"]["plus"]


def write(path, data):
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize("argv, match", [
    (["tune-rf", "--task", "obstacle", "--method", "analytic"],
     "reward.parameters.theta_plus: the analytic method needs"),
    (["tune-rf", "--task", "obstacle", "--p-plus", "1.5"], "--p-plus: expected"),
    (["tune-rf", "--task", "obstacle", "--p-minus", "0.8"], "--p-minus: expected"),
])
def test_tune_rf_errors(tmp_path, capsys, argv, match):
    assert main([*argv, "--json", str(tmp_path / "o.json")]) == 1
    err = capsys.readouterr().err.strip()
    assert match in err and "\n" not in err


@pytest.mark.parametrize("task, data, match", [
    ("centre", {"task": "obstacle", "parameters": {}}, "the centre task has no RF expression"),
    ("wall", {"task": "obstacle", "parameters": {}}, "tunes the obstacle task's RF, the run's "
                                                     "task is wall"),
    ("obstacle", {"task": "obstacle", "parameters": {"theta": 1}},
     "parameters.theta: not a parameter of the obstacle RF"),
    ("obstacle", {"task": "obstacle", "parameters": {"theta_plus": "x"}},
     "parameters: expected an object of names to finite numbers"),
    ("obstacle", {"parameters": {}}, "task: expected one of obstacle, wall"),
])
def test_bad_rf_params_files_are_one_line_errors(tmp_path, capsys, task, data, match):
    path = write(tmp_path / "p.json", data)
    assert main(["sim", "--task", task, "--rf-params", str(path),
                 "--out", str(tmp_path / "run")]) == 1
    err = capsys.readouterr().err.strip()
    assert match in err and "\n" not in err
