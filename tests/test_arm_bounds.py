"""Seed 000's arm bound avoidance: a small run learns to keep off the limits where random actions
hit them; the command's JSON shape, determinism and one-line errors (the real experiment is a
command: see the README)."""

from __future__ import annotations

import json

import pytest

from robotctl.cli import main
from robotctl.experiments.arm_bounds import arm_bounds


def test_a_small_run_learns_to_keep_the_arm_off_its_limits():
    r = arm_bounds(seed=3, moves=500, test_moves=300)
    assert r["theta_plus"] == pytest.approx(0.2) and r["theta_minus"] == pytest.approx(0.1)
    train, test, base = r["training"], r["test"], r["baseline"]
    assert train["rewarded"] > 0 and train["penalised"] > 0 and train["overbounds"] > 0
    assert test["moves"] == base["moves"] == 300
    # greedy: off the limits and out of the hot region; random actions from the same starts
    # hit the limits and stay near them (a policy that never moves would stay where it starts)
    assert test["overbounds"] == 0 and test["hot_region_fraction"] < 0.05
    assert base["overbounds"] >= 20 and base["hot_region_fraction"] > 0.3


def test_the_same_seed_gives_the_same_numbers():
    a, b = arm_bounds(seed=1, moves=150, test_moves=50), arm_bounds(seed=1, moves=150,
                                                                   test_moves=50)
    assert a == b and a != arm_bounds(seed=2, moves=150, test_moves=50)


def test_the_command_writes_the_issues_json_shape_and_a_plot(tmp_path, capsys):
    path = tmp_path / "arm.json"
    assert main(["experiment", "arm-bounds", "--seed", "1", "--moves", "150",
                 "--test-moves", "50", "--json", str(path)]) == 0
    assert path.with_suffix(".png").stat().st_size > 0
    result = json.loads(path.read_text())
    assert {"theta_plus", "theta_minus", "training", "test", "baseline", "wall_s"} <= result.keys()
    assert result["training"]["moves"] == 150 and isinstance(result["training"]["overbounds"], int)
    assert {"moves", "overbounds", "hot_region_fraction"} <= result["test"].keys()
    assert result["test"]["moves"] == result["baseline"]["moves"] == 50
    assert len(result["curves"]["reward"]) == len(result["curves"]["units"]) == 150
    assert "arm-bounds seed 1: greedy test" in capsys.readouterr().err


@pytest.mark.parametrize("argv, match", [
    (["--moves", "0"], "--moves: expected an integer >= 1, got 0"),
    (["--test-moves", "-5"], "--test-moves: expected an integer >= 1, got -5"),
    (["--seed", "-1"], "--seed: expected an integer >= 0, got -1"),
])
def test_bad_options_are_one_line(tmp_path, capsys, argv, match):
    assert main(["experiment", "arm-bounds", *argv, "--json", str(tmp_path / "a.json")]) == 1
    err = capsys.readouterr().err.strip()
    assert match in err and "\n" not in err
    assert not (tmp_path / "a.json").exists()
