"""The corridor task: simulated course and range finder, moves, masks, reward, supervisor,
tabular Q and the study's reproducibility."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from drivers import open_driver
from robotctl.cli import main
from robotctl.errors import ConfigError
from robotctl.experiments.corridor import corridor_config, record_route, run_trial
from robotctl.learners.base import Experience
from robotctl.learners.tabular import TabularConfig, TabularLearner
from robotctl.loop.explore import ExploreConfig, Explorer, SupervisedExplorer
from robotctl.runs.build import build_env
from robotctl.runs.config import RunConfig, RunSpec
from robotctl.supervised.actions import ACTIONS, action_code, action_vector
from robotctl.supervised.deds import HEADINGS, Deds, DedsSpec
from robotctl.supervised.supervisor import SupervisorTable, systematic_fill
from robotctl.tasks.corridor import CorridorConfig, seeds_reward
from sim_backend.corridor import CORRIDOR_GOAL, CORRIDOR_ROUTE, CORRIDOR_START

D = Deds(DedsSpec())
CONFIG = RunConfig(run=RunSpec(task="corridor", learner="tabular"))


def test_reward_preset_gives_the_seeds_baseline_check():
    kw = {"n_max": 256, "step_time_s": 1.75, "goal_reward": 2000.0}
    route = [seeds_reward(n, "", **kw) for n in range(1, 20)] + [seeds_reward(20, "goal", **kw)]
    assert sum(route) == 1667.5
    assert seeds_reward(7, "fail", **kw) == -448.0
    assert seeds_reward(256, "", **kw) == -448.0  # the step limit is an ordinary step


def test_the_study_uses_the_seeds_linear_epsilon_schedule():
    config = corridor_config(CONFIG, alpha=0.5, obstacles=False, p_supervisor=0.5,
                             supervisor="s.json", episodes=15, seed=0)
    explorer = Explorer(config.explore)
    assert [round(explorer.epsilon(e), 10) for e in range(15)] == [
        0.90, 0.84, 0.78, 0.72, 0.66, 0.60, 0.54, 0.48, 0.42, 0.36, 0.30, 0.24, 0.18, 0.12, 0.06]


def test_action_vectors_stand_for_the_four_codes():
    assert [action_code(action_vector(k)) for k in range(4)] == [0, 1, 2, 3]
    assert [action_code(np.array([a])) for a in (-1.0, -0.01, 0.0, 0.49, 1.0)] == [0, 1, 2, 2, 3]


def test_course_defaults_agree_with_the_simulator():
    c = CorridorConfig()
    assert c.start_pose == CORRIDOR_START and c.goal_pose == CORRIDOR_GOAL


def test_range_finder_sees_the_course_with_seeded_noise():
    driver = open_driver("sim://corridor?seed=3")
    scan = np.array(driver.read().range_scan)
    assert scan.shape == (180,)
    assert scan[0] == pytest.approx(0.18, abs=0.02) and scan[-1] == pytest.approx(0.18, abs=0.02)
    assert scan[89] == pytest.approx(1.44 - 0.5, abs=0.02)  # the end wall of corridor 1
    driver.simulation.place(CORRIDOR_START, seed=5)
    a = driver.read().range_scan
    driver.simulation.place(CORRIDOR_START, seed=5)
    assert driver.read().range_scan == a != tuple(scan)


def test_the_route_reaches_the_goal_with_completed_moves():
    with build_env(CONFIG) as env:
        state, _ = env.reset()
        start = D.decode(int(state[0]))
        assert (start["front_clear"], start["right_clear"], start["left_clear"]) == (1, 0, 0)
        assert start["heading"] == HEADINGS.index("E")
        rewards, poses = [], []
        for name in CORRIDOR_ROUTE:
            state, reward, terminated, _, info = env.step(action_vector(ACTIONS.index(name)))
            rewards.append(reward)
            poses.append(env.driver.pose)
        assert terminated and info["outcome"] == "goal"
        assert sum(rewards) == 1667.5
        x, y, heading = poses[0]
        assert x - CORRIDOR_START[0] == pytest.approx(0.1, abs=0.01) and y == CORRIDOR_START[1]
        assert math.degrees(poses[7][2]) == pytest.approx(-45, abs=3)  # one right turn
        assert poses[-1][:2] == pytest.approx(CORRIDOR_GOAL[:2], abs=0.02)
        assert env.driver.commands[-1][1:] == (0.0, 0.0)  # stopped


def test_a_masked_action_is_never_carried_out():
    with build_env(CONFIG) as env:
        state, _ = env.reset()
        assert not D.allowed(int(state[0]))[ACTIONS.index("right")]  # the wall on the right
        before, n = env.driver.pose, len(env.driver.commands)
        state, _, _, _, info = env.step(action_vector(ACTIONS.index("right")))
        assert env.driver.pose == pytest.approx(before)
        assert all(left == right == 0.0 for _, left, right in env.driver.commands[n:])
        assert info["masked"] == 1.0
        assert D.decode(int(state[0]))["previous_action"] == ACTIONS.index("stop")


class _Greedy:
    def __init__(self, code):
        self.code = code

    def greedy(self, state):
        return action_vector(self.code)


def test_the_supervised_explorer_never_chooses_a_masked_action():
    edited = np.full(D.n_states, ACTIONS.index("forward"))  # a hand-edited table: Forward always
    config = ExploreConfig(mode="supervised", p_supervisor=0.5, epsilon=0.9)
    explorer = SupervisedExplorer(config, edited, D.allowed_table)
    rng = np.random.default_rng(0)
    sources = set()
    for s in range(D.n_states):
        for _ in range(4):
            choice = explorer.choose(_Greedy(0), np.array([s]), rng)
            assert D.allowed(s)[action_code(choice.action)]
            sources.add(choice.source)
            if choice.source == "supervisor":
                assert action_code(choice.action) == ACTIONS.index("forward")
    assert sources == {"supervisor", "random", "greedy"}


def test_supervisor_choices_follow_p_supervisor():
    table = systematic_fill(D)
    rng = np.random.default_rng(1)
    explorer = SupervisedExplorer(ExploreConfig(mode="supervised", p_supervisor=0.5, epsilon=0.0),
                                  table, D.allowed_table)
    picks = [explorer.choose(_Greedy(0), np.array([36]), rng).source for _ in range(2000)]
    assert picks.count("supervisor") / 2000 == pytest.approx(0.5, abs=0.04)
    assert set(picks) == {"supervisor", "greedy"}


def test_tabular_q_update_by_hand_with_masked_entries_out_of_the_max():
    learner = TabularLearner(D.allowed_table, TabularConfig(alpha=0.5, gamma=0.9))
    s, s2 = 36, D.encode({"right_clear": 1})  # s2 allows stop and right only
    learner.table[s2] = [-10.0, -np.inf, -4.0, -np.inf]
    learner.learn(Experience(np.array([s]), action_vector(1), -1.75, np.array([s2])))
    assert learner.table[s, 1] == pytest.approx(0.5 * (-1.75 + 0.9 * -4.0))
    learner.learn(Experience(np.array([s]), action_vector(0), 2000.0, np.array([s2]), True))
    assert learner.table[s, 0] == 1000.0  # terminal: no bootstrap
    assert np.isneginf(learner.table[s, 2])  # right is masked in 36: not in the table
    policy = learner.snapshot()
    assert policy.greedy_code(s) == 0 and D.allowed(s)[policy.greedy_code(s)]


def test_systematic_fill_prefers_forward_right_left_and_turns_left_in_the_goal_region():
    fill = systematic_fill(D)
    assert ACTIONS[fill[36]] == "forward"
    assert ACTIONS[fill[D.encode({"right_clear": 1, "left_clear": 1})]] == "right"
    assert ACTIONS[fill[D.encode({"left_clear": 1})]] == "left"
    assert ACTIONS[fill[D.encode({"heading": 2})]] == "stop"  # a fail state
    south = D.encode({"front_clear": 1, "left_clear": 1, "goal_region": 1,
                      "heading": HEADINGS.index("S")})
    assert ACTIONS[fill[south]] == "left"
    assert ACTIONS[fill[south - HEADINGS.index("S") * 2 + HEADINGS.index("E") * 2]] == "forward"


def test_supervisor_table_file_round_trip_and_errors(tmp_path):
    table = SupervisorTable(D)
    table.record(36, ACTIONS.index("left"))
    path = tmp_path / "sup.json"
    table.save(path)
    data = json.loads(path.read_text())
    assert data["pairs"] == [{"state": 36, "bits": "0000100100", "action": "left"}]
    again = SupervisorTable.load(path, D)
    assert ACTIONS[again.actions[36]] == "left" and again.pairs == [(36, 3)]
    data["pairs"][0]["action"] = "jump"
    path.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match=r"sup.json: pairs\[0\].action: expected one of stop"):
        SupervisorTable.load(path, D)
    path.write_text("{not json")
    with pytest.raises(ConfigError, match="sup.json: not valid JSON"):
        SupervisorTable.load(path, D)


def test_experiment_command_rejects_a_bad_table_in_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "robotctl-supervisor-1", "fields": ["x"], "pairs": []}')
    code = main(["experiment", "corridor", "--trials", "1", "--episodes", "1", "--supervisor",
                 str(bad), "--json", str(tmp_path / "out.json")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and "bad.json: fields: the table is for ['x']" in err[0]


def test_a_trial_is_reproducible_and_the_table_drives_the_robot_to_the_goal(tmp_path):
    path = tmp_path / "sup.json"
    with build_env(CONFIG) as env:
        table = SupervisorTable(env.task.deds)
        assert record_route(env, CORRIDOR_ROUTE, table) == "goal"
    table.save(path)
    alone = run_trial(corridor_config(CONFIG, alpha=0.5, obstacles=False, p_supervisor=1.0,
                                      supervisor=path, episodes=1, seed=2))
    assert alone["episodes"][0]["outcome"] == "goal" and alone["episodes"][0]["return"] == 1667.5
    mixed = corridor_config(CONFIG, alpha=0.5, obstacles=False, p_supervisor=0.5,
                            supervisor=path, episodes=2, seed=1)
    assert run_trial(mixed) == run_trial(mixed)


def test_experiment_command_writes_the_issue_json_shape_and_a_plot(tmp_path, capsys):
    out, png = tmp_path / "c.json", tmp_path / "c.png"
    assert main(["experiment", "corridor", "--alphas", "0.9", "--trials", "1", "--episodes",
                 "1", "--json", str(out), "--plot", str(png)]) == 0
    results = json.loads(out.read_text())
    assert results["baseline"]["trials"] == 1 and results["baseline"]["goal_trials"] == 1
    (row,) = results["conditions"]
    assert {"alpha", "obstacles", "episodes", "goal_episodes", "fastest_s", "mean_s", "sd_s",
            "supervisor_match"} <= set(row)
    assert row["alpha"] == 0.9 and row["obstacles"] is False and row["episodes"] == 1
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "supervisor baseline" in capsys.readouterr().out


@pytest.mark.parametrize("args, message", [
    (["--alphas", "0.5,x"], "--alphas: expected comma-separated numbers"),
    (["--p-supervisor", "1.5"], "--p-supervisor: expected numbers in [0, 1]"),
    (["--runs", "0"], "--runs and --episodes: expected integers >= 1"),
    (["--trials", "0"], "--runs and --episodes: expected integers >= 1"),
    (["--seed", "-1"], "--seed: expected an integer >= 0, got -1"),
])
def test_experiment_command_rejects_bad_options_in_one_line(tmp_path, capsys, args, message):
    assert main(["experiment", "corridor", *args, "--json", str(tmp_path / "x.json")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


@pytest.mark.parametrize(("argv", "says"), [
    (["experiment"], ["corridor", "wall-following", "obstacle-avoidance", "examples:",
                      "robotctl experiment corridor --alphas", "robotctl experiment wall-following",
                      "robotctl experiment obstacle-avoidance", "arm-bounds",
                      "robotctl experiment arm-bounds"]),
    (["experiment", "corridor"], ["tabular Q with a supervisor", "--p-supervisor",
                                  "example: robotctl experiment corridor "]),
    (["experiment", "wall-following"], ["Dynamic-UPA", "--runs",
                                        "example: robotctl experiment wall-following "]),
    (["experiment", "obstacle-avoidance"], ["maximum IR estimator", "--runs",
                                            "example: robotctl experiment obstacle-avoidance "]),
    (["experiment", "arm-bounds"], ["analytic method", "overbounds", "--test-moves",
                                    "example: robotctl experiment arm-bounds "]),
])
def test_experiment_help_says_what_each_study_does_with_an_example(capsys, argv, says):
    with pytest.raises(SystemExit) as e:
        main([*argv, "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for text in says:
        assert text in out


def test_the_corridor_study_takes_runs_and_a_seed_as_every_experiment(tmp_path):
    def trials(*argv: str) -> list[dict]:
        out = tmp_path / f"c{len(list(tmp_path.iterdir()))}.json"
        assert main(["experiment", "corridor", "--alphas", "0.5", "--episodes", "2",
                     "--p-supervisor", "0.5", "--workers", "1", "--json", str(out), *argv]) == 0
        return json.loads(out.read_text())["conditions"][0]["per_trial"]

    two = trials("--runs", "2", "--seed", "3")
    assert len(two) == 2 and two[0] != two[1]
    assert trials("--runs", "1", "--seed", "4") == two[1:], "trial k has seed --seed + k"
