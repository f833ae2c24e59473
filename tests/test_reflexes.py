"""The RBF learner's two learning reflexes: their triggers, the wall task's reflex turn, and the
controller using them in training steps only (a simulated Khepera by a wall and in the open)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robotctl.errors import ConfigError
from robotctl.learners import RBFConfig
from robotctl.loop.explore import ExploreConfig
from robotctl.loop.reflexes import Reflexes
from robotctl.runs.build import build
from robotctl.runs.config import RunConfig, RunSpec
from robotctl.tasks import ObstacleConfig, ObstacleTask, WallConfig, WallTask
from robotctl.tasks.base import Start

NOTHING = np.full(8, 0.02)  # the simulated ring's baseline: nothing within range


def test_the_triggers():
    reflexes = Reflexes(no_signal=0.05, bump=0.98, action=np.array([-0.25]))
    assert reflexes.no_signal_action(NOTHING + 0.03).tolist() == [-0.25]
    seen = NOTHING.copy()
    seen[2] = 0.3
    assert reflexes.no_signal_action(seen) is None
    seen[4] = 0.99
    assert reflexes.bumped(seen) and not reflexes.bumped(NOTHING)
    with pytest.raises(ConfigError, match="^bump: expected"):
        RBFConfig(no_signal=0.5, bump=0.4)


def test_the_reflex_turns():
    wall = WallTask(WallConfig())
    assert wall.reflex_action() == pytest.approx([-20 / 45])  # 20 deg clockwise
    assert ObstacleTask(ObstacleConfig()).reflex_action().tolist() == [0.0]


def run_from(pose, *, reflexes: bool, evaluation: bool, w_a: float | None = None):
    """One two-move episode of the obstacle task from ``pose``, greedy (no random actions);
    returns the step records, the wheel commands and the robot's final pose."""
    config = RunConfig(run=RunSpec(task="obstacle", learner="rbf", episodes=1, eval_episodes=0),
                       obstacle=ObstacleConfig(steps_per_episode=2),
                       rbf=RBFConfig(reflexes=reflexes), explore=ExploreConfig(mode="none"))
    with build(config) as r:
        if w_a is not None:  # one unit everywhere: turn by w_a
            r.learner.w_s, r.learner.w_q = np.full((1, 8), 0.02), np.array([1.0])
            r.learner.w_a = np.array([w_a])
            r.thread._policy = r.learner.snapshot()
        r.env.task.start = lambda rng: Start("test", pose[2], pose=pose)
        sim = r.env.driver.simulation
        records = []
        r.controller.hooks.append(records.append)
        with r.thread:
            r.controller.episode(0, evaluation=evaluation)
        return records, sim.commands, sim.pose


# 12 mm in front of the obstacle arena's east wall (x = 0.8 m, 5 mm thick), facing it
BY_THE_WALL = (0.8 - 0.005 - 0.0275 - 0.012, 0.7, 0.0)


def test_a_collision_in_training_undoes_the_forward_step():
    records, commands, _ = run_from(BY_THE_WALL, reflexes=True, evaluation=False)
    assert records[0].experience.next_state.max() >= 0.98  # it bumped, and learns that
    backwards = [c for c in commands if c[1] < 0 and c[2] < 0]
    assert backwards, "no reverse move after the bump"
    # the second move starts from the undone position, 20 mm back from the contact: the front
    # sensors read (30 / 45) ** 2 of full scale
    assert 0.3 < records[1].experience.state[2:4].max() < 0.6


def test_no_reflex_in_greedy_evaluation_or_when_off():
    for reflexes, evaluation in ((True, True), (False, False)):
        _, commands, _ = run_from(BY_THE_WALL, reflexes=reflexes, evaluation=evaluation)
        assert not [c for c in commands if c[1] < 0 and c[2] < 0]


def test_nothing_in_sight_moves_straight_on_in_training_only():
    open_floor = (0.45, 0.4, 0.0)
    records, _, pose = run_from(open_floor, reflexes=True, evaluation=False, w_a=1.0)
    assert [rec.source for rec in records] == ["reflex", "reflex"]
    assert [rec.experience.action.tolist() for rec in records] == [[0.0], [0.0]]
    assert pose[2] == pytest.approx(0.0, abs=0.02) and pose[0] > 0.48
    records, _, pose = run_from(open_floor, reflexes=True, evaluation=True, w_a=1.0)
    assert [rec.source for rec in records] == ["greedy", "greedy"]
    assert abs(math.remainder(pose[2], math.tau)) == pytest.approx(math.pi, abs=0.05)  # 2 x 90
