"""The greedy evaluation after training: greedy actions, nothing learned or stored, its own
starts, reported in summary.json and redone by a resume that finds it missing."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from robotctl.cli import main
from robotctl.errors import ConfigError
from robotctl.loop.controller import StepRecord
from robotctl.runs.build import build
from robotctl.runs.config import RunConfig, from_mapping
from robotctl.runs.store import RunStore


def config(**run) -> RunConfig:
    base = from_mapping(RunConfig, {"centre": {"steps_per_episode": 8}}, "test")
    return dataclasses.replace(base, run=dataclasses.replace(base.run, **run))


def test_evaluation_acts_greedily_learns_nothing_and_stays_out_of_the_store(tmp_path):
    records: list[StepRecord] = []
    with build(config(episodes=2, eval_episodes=3, seed=5), out=tmp_path / "r") as run:
        run.controller.hooks.append(records.append)
        summary = run.execute()
        policy = run.thread.current()
        training_steps = sum(e.steps for e in run.results)
        assert run.thread.offered == training_steps  # nothing offered while evaluating
        evaluated = [r for r in records if r.evaluation]
        assert len(evaluated) == sum(e.steps for e in run.evaluation) > 0
        for r in evaluated:
            assert r.explore_p == 0.0 and not r.learned
            np.testing.assert_array_equal(r.experience.action, policy.greedy(r.experience.state))
    ev = summary["evaluation"]
    assert ev["episodes"] == 3 and len(ev["final_distance"]) == 3
    assert ev["mean_final_distance"] == pytest.approx(np.mean(ev["final_distance"]))
    evaluated_returns = [sum(r.experience.reward for r in evaluated if r.episode == e.index)
                         for e in run.evaluation]
    assert ev["returns"] == pytest.approx(evaluated_returns)
    assert ev["mean_return"] == pytest.approx(np.mean(evaluated_returns))
    assert json.loads((tmp_path / "r" / "summary.json").read_text())["evaluation"] == ev
    with RunStore.open(tmp_path / "r" / "run.db") as store:
        assert store.counts()["experiences"] == training_steps


def test_evaluation_starts_depend_on_the_seed_only():
    def starts(**run) -> tuple[list[str], list[str]]:
        with build(config(**run)) as r:
            r.execute()
            return [e.start for e in r.results], [e.start for e in r.evaluation]

    training, evaluation = starts(episodes=6, eval_episodes=6, seed=3, learner="random")
    assert evaluation == starts(episodes=3, eval_episodes=6, seed=3, learner="wirefit")[1]
    assert evaluation != starts(episodes=1, eval_episodes=6, seed=4, learner="random")[1]
    assert evaluation != training  # a stream of its own, not the training episodes' starts


def test_no_evaluation_with_zero_episodes(tmp_path):
    s = json.loads(_sim(tmp_path, "--eval-episodes", "0").read_text())
    assert s["evaluation"] is None


def test_a_resume_runs_a_missing_evaluation_and_keeps_a_finished_one(tmp_path):
    first = json.loads(_sim(tmp_path, "--eval-episodes", "2").read_text())
    path = tmp_path / "out" / "summary.json"
    path.write_text(json.dumps({**first, "evaluation": None}))  # as if killed while evaluating
    assert main(["sim", "--out", str(tmp_path / "out"), "--resume"]) == 0
    again = json.loads(path.read_text())
    assert again["evaluation"] == first["evaluation"]
    assert again["episodes"] == first["episodes"]
    # a finished evaluation is kept: a restarted daemon does not drive it again
    marked = {**again["evaluation"], "mean_final_distance": 123.0}
    path.write_text(json.dumps({**again, "evaluation": marked}))
    assert main(["sim", "--out", str(tmp_path / "out"), "--resume"]) == 0
    assert json.loads(path.read_text())["evaluation"] == marked


def test_a_bad_eval_episodes_is_a_one_line_error(tmp_path, capsys):
    assert main(["sim", "--eval-episodes", "-1", "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err.strip()
    assert err == ("robotctl sim: error: --eval-episodes: expected an integer in [0, 1000000], "
                   "got -1")
    assert not (tmp_path / "o" / "summary.json").exists()


def test_eval_episodes_in_config_is_checked():
    with pytest.raises(ConfigError,
                       match=r"run\.eval_episodes: expected an integer in \[0, 1000000\]"):
        from_mapping(RunConfig, {"run": {"eval_episodes": -2}}, "f.toml")


def _sim(tmp_path, *args: str):
    cfg = tmp_path / "short.toml"
    cfg.write_text("[run]\nepisodes = 1\n[centre]\nsteps_per_episode = 6\n")
    assert main(["sim", "--config", str(cfg), "--out", str(tmp_path / "out"), *args]) == 0
    return tmp_path / "out" / "summary.json"
