"""Dynamic-UPA during learning (a step hook through build()), and the experiment functions and
command on tiny budgets (the real experiments are commands: see the README)."""

from __future__ import annotations

import dataclasses
import json

import pytest

from robotctl.cli import main
from robotctl.common.atomic_files import load_npz, read_extra, save_npz
from robotctl.errors import CheckpointError, ConfigError
from robotctl.reward.tuning import UPAConfig
from robotctl.runs.build import build
from robotctl.runs.config import RunConfig, RunSpec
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


def test_dynamic_upa_needs_an_rf_task():
    centre = RunConfig(run=RunSpec(task="centre", episodes=1), upa=UPAConfig(dynamic=True))
    with pytest.raises(ConfigError, match="upa.dynamic: the centre task has no RF"):
        build(centre)


def stopped(config: RunConfig, out, after_steps: int) -> None:
    """Run ``config`` into ``out`` and stop it with Ctrl-C after ``after_steps`` steps."""
    seen = []
    with build(config, out=out) as r:
        def interrupt(record) -> None:
            seen.append(record)
            if len(seen) == after_steps:
                raise KeyboardInterrupt
        r.controller.hooks.append(interrupt)
        with pytest.raises(KeyboardInterrupt):
            r.execute()


def test_a_dynamic_upa_run_stopped_half_way_resumes_to_the_uninterrupted_run(tmp_path):
    # RBF + Dynamic-UPA: the tuner's state and the snapshots' random streams both resume
    cfg = dataclasses.replace(config(), run=dataclasses.replace(config().run, episodes=3))
    with build(cfg, out=tmp_path / "whole") as r:
        expected = r.execute()
    stopped(cfg, tmp_path / "cut", after_steps=22)  # in episode 2 of 3 (15 steps each)
    cut = json.loads((tmp_path / "cut" / "summary.json").read_text())
    assert len(cut["episodes"]) == 1 and not cut["complete"]
    with build(cfg, out=tmp_path / "cut", resume=True) as r:
        assert r.env.task.rf.parameters != config().obstacle.reward.parameters, \
            "the RF resumes with the checkpoint's theta"
        resumed = r.execute()
    for s in (expected, resumed):
        s.pop("wall_s")
    assert resumed == expected
    trajectories = [json.loads((tmp_path / d / "dynamic_upa.json").read_text())
                    for d in ("whole", "cut")]
    assert trajectories[1] == trajectories[0] and trajectories[0]["iterations"] == 45


def test_a_checkpoint_without_the_tuners_state_is_a_one_line_error(tmp_path):
    stopped(config(), tmp_path / "run", after_steps=20)  # in the evaluation: trained
    path = tmp_path / "run" / "checkpoint.npz"
    kind, arrays, meta = load_npz(path)
    extra = read_extra(path)
    del extra["dynamic_upa"]  # as an older version wrote it
    save_npz(path, kind, arrays, meta, extra)
    (tmp_path / "run" / "checkpoint.prev.npz").unlink(missing_ok=True)
    with pytest.raises(CheckpointError, match=r"checkpoint.npz: holds no Dynamic-UPA state"):
        build(config(), out=tmp_path / "run", resume=True)


@pytest.mark.parametrize("argv, match", [
    (["--runs", "0"], "--runs: expected an integer >= 1"),
    (["--seed", "-1"], "--seed: expected an integer >= 0"),
    (["--targets", "0.3"], "--targets: expected two numbers P_PLUS,P_MINUS, got '0.3'"),
    (["--targets", "0.3,2"], "--targets: expected numbers in [0, 1]"),
    (["--theta", "0.3"], "--theta: expected two numbers THETA_PLUS,THETA_MINUS, got '0.3'"),
    (["--arms", "learned,random"], "--arms: expected arms of learned,hand_rule,plain,dynamic_upa,"
                                   " got 'learned,random'"),
])
def test_experiment_errors_are_one_line(tmp_path, capsys, argv, match):
    assert main(["experiment", "wall-following", *argv, "--json",
                 str(tmp_path / "w.json")]) == 1
    err = capsys.readouterr().err.strip()
    assert match in err and "\n" not in err
