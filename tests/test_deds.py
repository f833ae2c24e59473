"""Discrete-event states: the seeds' worked values, masks, terminals, sensing, config errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robotctl.errors import ConfigError
from robotctl.runs.config import load_config
from robotctl.supervised.actions import ACTIONS
from robotctl.supervised.deds import HEADINGS, Deds, DedsSpec, PredicateSpec, heading_bin

D = Deds(DedsSpec())


def test_seed_worked_values():
    e = HEADINGS.index
    assert D.bits == 10 and D.n_states == 1024
    assert D.encode({"scan_match": 1}) == 512
    assert D.encode({"front_clear": 1}) == 32
    assert D.encode({"right_clear": 1, "front_clear": 1, "left_clear": 1}) == 112
    assert D.encode({"front_clear": 1, "heading": e("E")}) == 36  # the typical start
    assert D.encode({"heading": e("SE")}) == 10
    assert D.encode({"goal_region": 1}) == 1
    after_forward = {**D.decode(639), "previous_action": ACTIONS.index("forward")}
    assert D.decode(639)["previous_action"] == 0 and D.encode(after_forward) == 767
    assert all(D.encode(D.decode(s)) == s for s in range(1024))


def test_masks_remove_1536_of_4096_pairs_and_never_stop():
    assert D.allowed_table.shape == (1024, 4)
    assert (~D.allowed_table).sum() == 1536
    assert D.allowed_table[:, 0].all()
    blocked_front = D.encode({"right_clear": 1, "left_clear": 1})
    assert list(D.allowed(blocked_front)) == [True, False, True, True]
    assert list(D.allowed(112)) == [True, True, True, True]


def test_fail_and_goal_states():
    assert D.is_fail(D.encode({"heading": 2, "scan_match": 1}))  # all three blocked
    assert not D.is_fail(36)
    goal = D.encode({"scan_match": 1, "goal_region": 1, "heading": HEADINGS.index("E")})
    assert D.is_goal(goal)
    assert not D.is_goal(goal - 1)  # not in the region
    assert not D.is_goal(D.encode({"scan_match": 1, "goal_region": 1, "heading": 0}))  # facing N


def test_heading_bins_follow_the_seeds_order_ccw_from_east():
    got = [HEADINGS[heading_bin(math.radians(a))] for a in range(0, 360, 45)]
    assert got == ["E", "NE", "N", "NW", "W", "SW", "S", "SE"]
    assert HEADINGS[heading_bin(math.radians(-22))] == "E"
    assert HEADINGS[heading_bin(math.radians(23))] == "NE"


def _observe(deds: Deds, scan: np.ndarray, **kw) -> dict[str, int]:
    args = {"pose": (0.0, 0.0, 0.0), "previous_action": 0, "goal_xy": (10.0, 10.0),
            "goal_scan": None, **kw}
    return deds.decode(deds.observe(scan=scan, **args))


def test_sectors_thresholds_and_the_forward_component():
    far = np.full(180, 5.0)
    assert _observe(D, far) | {} == {**_observe(D, far), "right_clear": 1, "front_clear": 1,
                                       "left_clear": 1}
    right = far.copy()
    right[20] = 0.9  # 20.5 deg: inside the right sector only
    v = _observe(D, right)
    assert (v["right_clear"], v["front_clear"], v["left_clear"]) == (0, 1, 1)
    side = far.copy()
    side[69] = 1.2  # 69.5 deg: forward component 1.12 < 1.45 blocks the front; 1.2 > 1.0 left ok
    v = _observe(D, side)
    assert (v["front_clear"], v["left_clear"], v["right_clear"]) == (0, 1, 1)
    v = _observe(D.scaled(0.2), right)  # a Thymio: 0.9 m is far beyond 0.2 m
    assert v["right_clear"] == 1


def test_goal_region_scan_match_and_previous_action():
    scan = np.full(180, 2.0)
    v = _observe(D, scan, pose=(7.1, 12.9, math.pi / 2), goal_xy=(10.0, 10.0),
                 previous_action=3, goal_scan=scan + 0.29)
    assert v == {**v, "goal_region": 1, "scan_match": 1, "previous_action": 3,
                 "heading": HEADINGS.index("N")}
    v = _observe(D, scan, pose=(6.9, 10.0, 0.0), goal_scan=scan + 0.31)
    assert (v["goal_region"], v["scan_match"]) == (0, 0)
    near = scan + 0.31
    near[:18] = scan[:18]  # exactly 10%: not more than 10%
    assert _observe(D, scan, goal_scan=near)["scan_match"] == 0
    near[18] = scan[18]
    assert _observe(D, scan, goal_scan=near)["scan_match"] == 1


def test_a_layout_declared_in_toml(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text("""
[corridor.state]
requires = [["forward", "ahead"]]
goal = ["home"]
[[corridor.state.fields]]
name = "ahead"
kind = "sector_clear"
from_deg = 80
to_deg = 100
threshold_m = 0.5
[[corridor.state.fields]]
name = "home"
kind = "goal_region"
half_size_m = 1.0
""")
    deds = Deds(load_config(path).corridor.state)
    assert deds.bits == 2 and deds.n_states == 4
    assert deds.encode({"ahead": 1}) == 2 and deds.is_goal(1) and not deds.is_goal(2)
    assert list(deds.allowed(0)) == [True, False, True, True]


@pytest.mark.parametrize("toml, message", [
    ('[[corridor.state.fields]]\nname = "x"\nkind = "laser"\n',
     "corridor.state.fields[0].kind: expected a predicate kind, one of scan_match"),
    ('[corridor.state]\nrequires = [["forward", "nose_clear"]]\n',
     "corridor.state.requires[0]: expected a field of the layout"),
    ('[corridor.state]\ngoal = ["heading=EAST"]\n', "corridor.state.goal[0]: expected name=VALUE"),
    ('[[corridor.state.fields]]\nname = "x"\nkind = "sector_clear"\nthreshold_m = -1\n',
     "threshold_m: expected a length > 0 m"),
])
def test_bad_layouts_are_one_line_errors_naming_file_and_key(tmp_path, toml, message):
    path = tmp_path / "bad.toml"
    path.write_text(toml)
    with pytest.raises(ConfigError) as e:
        load_config(path)
    assert str(e.value).startswith(f"{path}: ") and message in str(e.value)
    assert "\n" not in str(e.value)


def test_encode_rejects_unknown_fields_and_values_that_do_not_fit():
    with pytest.raises(ConfigError, match="unknown"):
        D.encode({"nose": 1})
    with pytest.raises(ConfigError, match="does not fit"):
        D.encode({"heading": 8})
    with pytest.raises(ConfigError, match="kind"):
        PredicateSpec("x", "laser")
