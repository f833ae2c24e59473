"""The Khepera experiments arm against arm, on tiny budgets: the JSON shape of issue 20, the
shared hand rule, the learning curve and its criterion (the real experiments are commands: see
BENCHMARKS.md)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from robotctl.cli import main
from robotctl.experiments import khepera
from robotctl.experiments.khepera import moves_to_criterion, obstacle_avoidance, wall_following
from robotctl.experiments.khepera_rules import freest


@pytest.fixture
def tiny(monkeypatch):
    """Learning arms of 16 training moves (episodes of 8), a curve point after 8."""
    monkeypatch.setitem(khepera.LEARNED_MOVES, "obstacle", 16)
    monkeypatch.setitem(khepera.LEARNED_MOVES, "wall", 16)
    monkeypatch.setattr(khepera, "SEED000_EPISODES", 2)
    monkeypatch.setattr(khepera, "CURVE_MOVES", (8,))
    return dict(runs=2, seed=3, test_moves=10, steps_per_episode=8)


def test_obstacle_avoidance_writes_one_object_per_arm(tiny):
    result = obstacle_avoidance(**tiny, arms=["learned", "random", "seed000_maximum"])
    assert list(result)[2:] == ["hand_rule", "learned", "random", "seed000_maximum"]
    for arm in ("hand_rule", "learned", "random", "seed000_maximum"):
        table = result[arm]
        assert table["runs"] == 2
        for key in ("test_collisions", "moves_in_contact", "distance_m"):
            assert len(table[key]) == 2, (arm, key)
        assert [d["seed"] for d in table["details"]] == [3, 4]
        assert all(d["test_moves"] == 10 for d in table["details"])
        assert all(0 <= c <= m for c, m in zip(table["test_collisions"],
                                               table["moves_in_contact"], strict=True))
    assert result["hand_rule"]["distance_m"] == pytest.approx([0.2, 0.2], abs=0.01), \
        "10 free moves of 20 mm"
    learned = result["learned"]
    assert learned["details"][0]["training_moves"] == 16
    assert learned["curve"]["training_moves"] == [8, 16]
    assert [c[-1] for c in learned["curve"]["test_collisions"]] == learned["test_collisions"]
    assert result["seed000_maximum"]["details"][0]["dynamic_upa"]["iterations"] == 16
    assert (result["seed000_maximum"]["p_plus"], result["seed000_maximum"]["p_minus"]) == \
        (0.6, 0.1)


def test_wall_following_judges_every_arm_by_the_rule_in_the_json(tiny):
    result = wall_following(**tiny, targets=(0.3, 0.3))
    assert result["acceptance"] == khepera.WALL_ACCEPTANCE and result["test_arena"] == "circle"
    assert list(result)[2:] == ["learned", "hand_rule", "plain", "dynamic_upa"]
    for arm in ("learned", "hand_rule", "plain", "dynamic_upa"):
        rows = result[arm]["details"]
        assert result[arm]["acceptable"] == sum(r["acceptable"] for r in rows)
        for r in rows:
            assert r["acceptable"] == khepera.acceptable(
                r["test_collisions"], [r["test_min_s6"]], [r["test_mean_abs_ds6"]])
    assert result["plain"]["details"][0]["dynamic_upa"] is None
    assert (result["dynamic_upa"]["p_plus"], result["dynamic_upa"]["p_minus"]) == (0.3, 0.3)
    seed000 = wall_following(**tiny, preset="seed000", theta=(0.1, 0.2))
    assert list(seed000)[2:] == ["hand_rule", "plain", "dynamic_upa"]
    assert seed000["plain"]["details"][0]["parameters"] == {"theta_plus": 0.1,
                                                            "theta_minus": 0.2}


def test_the_criterion_is_where_the_curve_stays_at_or_under_two():
    assert moves_to_criterion([250, 500, 1000, 2000], [9, 1, 3, 0]) == 2000
    assert moves_to_criterion([250, 500, 1000, 2000], [9, 1, 2, 0]) == 500
    assert moves_to_criterion([250, 500, 1000], [2, 2, 1]) == 250
    assert moves_to_criterion([250, 500], [0, 3]) is None


def test_the_hand_rule_steers_the_freest_front_direction():
    clear = np.full(8, 0.02)
    assert freest(clear) == 0.0
    pin_right = clear.copy()
    pin_right[[3, 4]] = 0.6, 0.4
    assert freest(pin_right) == 1.0, "left is freest (the left diagonal is spread by s1's 0.02)"
    wall_left = clear.copy()
    wall_left[[0, 1, 2]] = 0.9, 0.7, 0.3
    assert freest(wall_left) < 0


def test_the_obstacle_command_resumes_and_refuses_unknown_arms(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(khepera.LEARNED_MOVES, "obstacle", 400)
    out = tmp_path / "o.json"
    argv = ["experiment", "obstacle-avoidance", "--runs", "1", "--seed", "0", "--no-curve",
            "--arms", "learned,random", "--json", str(out)]
    assert main(argv) == 0
    result = json.loads(out.read_text())
    assert {"hand_rule", "learned", "random"} <= set(result)
    assert result["hand_rule"]["details"][0]["test_moves"] == 1000
    assert main(["experiment", "obstacle-avoidance", "--arms", "learned,bogus", "--json",
                 str(tmp_path / "x.json")]) == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "--arms: expected arms of learned,hand_rule,random,seed000_maximum," in err
