"""The centre task: state, reward, loss of the patch, starts, actions, config ranges."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.base import Sensors
from robotctl.errors import ConfigError
from robotctl.tasks import CentreConfig, CentreTask

S = Sensors(time_s=0.0)


def task() -> CentreTask:
    return CentreTask(CentreConfig(), (320, 240), action_time_s=0.5)


def test_state_is_normalised_centroid_and_reward_minus_distance():
    t = task()
    obs = t.observe({"red": (159.5, 119.5)}, S)
    assert obs.state == pytest.approx([0.5, 0.5])
    assert obs.reward == pytest.approx(0.0) and not obs.terminal
    obs = t.observe({"red": (319.5, -0.5)}, S)  # the top-right corner of the image
    assert obs.state == pytest.approx([1.0, 0.0])
    assert obs.reward == pytest.approx(-math.hypot(0.5, 0.5))


def test_losing_the_patch_ends_the_episode_with_the_penalty_and_last_state():
    t = task()
    seen = t.observe({"red": (200.0, 100.0)}, S)
    lost = t.observe({"red": None}, S)
    assert lost.terminal and lost.outcome == "lost"
    assert lost.reward == -1.0 < -math.hypot(0.5, 0.5)
    assert np.array_equal(lost.state, seen.state)
    assert lost.metrics["distance"] == seen.metrics["distance"]


def test_starts_put_the_patch_at_distance_quarter_with_eight_headings():
    t = task()
    rng = np.random.default_rng(0)
    headings = set()
    for _ in range(200):
        p = t.start(rng)
        assert p.landmark == "red" and p.pose is None
        assert math.hypot(p.landmark_xy[0] - 0.5, p.landmark_xy[1] - 0.5) == pytest.approx(0.25)
        headings.add(round(math.degrees(p.heading_rad)))
    assert headings == {0, 45, 90, 135, 180, 225, 270, 315}


class Recorder:
    def __init__(self):
        self.calls = []

    def drive(self, left, right, seconds):
        self.calls.append((left, right, seconds))


def test_act_drives_clipped_wheels_for_the_action_time():
    motion = Recorder()
    task().act(np.array([1.7, -0.3]), motion)
    assert motion.calls == [(1.0, -0.3, 0.5)]


@pytest.mark.parametrize("field, value", [
    ("steps_per_episode", 0), ("start_distance", -0.1), ("start_distance", 3.0),
    ("start_distance", 0.0), ("orientations", 0), ("lost_penalty", float("nan")),
    ("lost_penalty", -1.0), ("lost_penalty", 0.5), ("colour", ""),
])
def test_config_values_out_of_range_are_refused(field, value):
    with pytest.raises(ConfigError, match=f"^{field}: expected"):
        CentreConfig(**{field: value})
