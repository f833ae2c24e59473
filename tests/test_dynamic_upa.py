"""Dynamic-UPA during learning (a step hook through build()), and the experiment functions and
command on tiny budgets (the real experiments are commands: see the README)."""

from __future__ import annotations

import json

import pytest

from robotctl.build import build
from robotctl.cli import main
from robotctl.config import RunConfig, RunSpec
from robotctl.errors import ConfigError
from robotctl.reward import experiments
from robotctl.reward.experiments import obstacle_avoidance, wall_following
from robotctl.reward.tuning import UPAConfig
from robotctl.tasks import ObstacleConfig


def config(**run) -> RunConfig:
    return RunConfig(run=RunSpec(task="obstacle", learner="rbf", episodes=1, eval_episodes=1,
                                 **run),
                     obstacle=ObstacleConfig(steps_per_episode=15),
                     upa=UPAConfig(p_plus=0.6, p_minus=0.1, dynamic=True))


def test_dynamic_upa_retunes_the_rf_every_training_step_and_records_it(tmp_path):
    with build(config(), out=tmp_path / "run") as r:
        before = dict(r.env.task.rf.parameters)
        r.execute()
        after = dict(r.env.task.rf.parameters)
    saved = json.loads((tmp_path / "run" / "dynamic_upa.json").read_text())
    assert saved["iterations"] == 15 and len(saved["trajectory"]) == 15, "evaluation left out"
    assert after != before
    assert after == {"theta_plus": saved["theta_plus"], "theta_minus": saved["theta_minus"]}
    assert (saved["p_plus"], saved["p_minus"]) == (0.6, 0.1)


def test_dynamic_upa_needs_an_rf_task_and_is_not_resumable(tmp_path):
    centre = RunConfig(run=RunSpec(task="centre", episodes=1), upa=UPAConfig(dynamic=True))
    with pytest.raises(ConfigError, match="upa.dynamic: the centre task has no RF"):
        build(centre)
    with build(config(), out=tmp_path / "run") as r:
        r.execute()
    with pytest.raises(ConfigError, match="cannot be resumed"):
        build(config(), out=tmp_path / "run", resume=True)


def test_the_experiments_report_the_issues_json_shapes(monkeypatch):
    tiny = dict(runs=1, seed=0, episodes=1, test_moves=8, steps_per_episode=8)
    tested_in = []
    real = experiments.build_env
    monkeypatch.setattr(experiments, "build_env",
                        lambda config: tested_in.append(config.run.driver) or real(config))
    wall = wall_following(**tiny, targets=(0.3, 0.3))
    assert tested_in == ["sim://circle?seed=0"] * 2, "trained on the course, tested by the circle"
    assert wall["test_arena"] == "circle"
    assert (wall["dynamic_upa"]["p_plus"], wall["dynamic_upa"]["p_minus"]) == (0.3, 0.3)
    for variant in ("plain", "dynamic_upa"):
        assert wall[variant]["runs"] == 1 and wall[variant]["acceptable"] in (0, 1)
        assert wall[variant]["details"][0]["test_moves"] == 8
    assert wall["plain"]["details"][0]["dynamic_upa"] is None
    obstacle = obstacle_avoidance(**tiny)
    for variant in ("integral", "maximum"):
        assert len(obstacle[variant]["test_collisions"]) == 1
        assert obstacle[variant]["details"][0]["dynamic_upa"]["iterations"] == 8


@pytest.mark.parametrize("argv, match", [
    (["--runs", "0"], "--runs: expected an integer >= 1"),
    (["--seed", "-1"], "--seed: expected an integer >= 0"),
    (["--targets", "0.3"], "--targets: expected two numbers P_PLUS,P_MINUS, got '0.3'"),
    (["--targets", "0.3,2"], "--targets: expected numbers in [0, 1]"),
])
def test_experiment_errors_are_one_line(tmp_path, capsys, argv, match):
    assert main(["experiment", "wall-following", *argv, "--json",
                 str(tmp_path / "w.json")]) == 1
    err = capsys.readouterr().err.strip()
    assert match in err and "\n" not in err
