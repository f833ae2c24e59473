"""The Gymnasium adapter: Gymnasium's own checker, the same steps as the RobotEnv that build()
makes, and starts that depend on the seed only."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from robotctl.runs.build import build
from robotctl.runs.config import RunConfig
from robotctl.tasks import TASKS
from tests.components import require

gymnasium = require("gymnasium", "the 'gym' extra: pip install -e '.[gym]'")
from gymnasium.utils.env_checker import check_env  # noqa: E402

import robotctl.gym  # noqa: E402


@pytest.mark.parametrize("task", TASKS)
def test_every_task_is_registered_and_passes_gymnasiums_checker(task):
    env = gymnasium.make(robotctl.gym.env_id(task), seed=0)
    try:
        check_env(env.unwrapped, skip_render_check=True)
    finally:
        env.close()


def test_it_steps_exactly_like_the_robot_env_build_makes():
    actions = np.random.default_rng(0).uniform(-1, 1, (12, 2))
    config = RunConfig()
    config = dataclasses.replace(config, run=dataclasses.replace(config.run, seed=3))
    with build(config) as run:
        state, _ = run.env.reset(seed=3)
        expected = [state] + [run.env.step(a)[0] for a in actions]
    env = robotctl.gym.RobotctlEnv(seed=3)
    try:
        obs, _ = env.reset(seed=3)
        got = [obs] + [env.step(a.astype(np.float32))[0] for a in actions]
    finally:
        env.close()
    # float32 observations of the same states (a float32 action differs by < 1e-7 from its
    # float64 original, which the simulator turns into the same pixels here)
    np.testing.assert_allclose(np.array(got), np.array(expected), atol=1e-6)


def test_reset_with_a_seed_replays_the_starts_of_that_seed():
    env = robotctl.gym.RobotctlEnv(seed=0)
    try:
        def starts(seed: int | None, n: int) -> list[str]:
            first = env.reset(seed=seed)[1]["start"]
            return [first] + [env.reset()[1]["start"] for _ in range(n - 1)]

        a = starts(5, 6)
        info = env.step(env.action_space.sample())[4]
        assert info["episode_index"] == 5 and "episode" not in info  # SB3's key left free
        assert starts(5, 6) == a
        assert starts(6, 6) != a
    finally:
        env.close()
    config = RunConfig()
    spec = dataclasses.replace(config.run, seed=5, episodes=6, eval_episodes=0, learner="random")
    with build(dataclasses.replace(config, run=spec,
                                   centre=dataclasses.replace(config.centre,
                                                              steps_per_episode=1))) as run:
        run.execute()
        assert [e.start for e in run.results] == a  # the starts robotctl sim meets


def test_without_gymnasium_the_import_names_the_extra():
    code = "import sys; sys.modules['gymnasium'] = None; import robotctl.gym"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode != 0
    assert "robotctl.gym needs the 'gym' extra: pip install -e '.[gym]'" in p.stderr


@pytest.mark.parametrize("action", [
    [0.5], [0.5, 0.5, 0.5], [[0.5, 0.5]], [np.nan, 0.0], [0.0, np.inf], [-np.inf, 0.0],
    [1.5, 0.0], "ab", None,
])
def test_an_action_outside_the_space_is_refused_and_the_robot_not_driven(action):
    env = robotctl.gym.RobotctlEnv(seed=0)
    try:
        env.reset(seed=0)
        steps = env.env.steps
        with pytest.raises(ValueError, match=r"action: expected a finite array of shape \(2,\)"):
            env.step(action)
        assert env.env.steps == steps  # nothing carried out, nothing rewarded
        env.step(np.zeros(2, np.float32))  # the episode goes on with a good one
    finally:
        env.close()


def test_step_after_the_end_of_an_episode_raises_until_reset():
    config = RunConfig()
    config = dataclasses.replace(config, centre=dataclasses.replace(config.centre,
                                                                    steps_per_episode=2))
    env = robotctl.gym.RobotctlEnv(seed=0, config=config)
    try:
        with pytest.raises(gymnasium.error.ResetNeeded):
            env.step(np.zeros(2, np.float32))  # before the first reset
        env.reset(seed=0)
        ended = False
        while not ended:
            _, _, terminated, truncated, _ = env.step(np.zeros(2, np.float32))
            ended = terminated or truncated
        steps = env.env.steps
        with pytest.raises(gymnasium.error.ResetNeeded, match="reset"):
            env.step(np.zeros(2, np.float32))
        assert env.env.steps == steps  # the robot was not driven again
        env.reset()
        env.step(np.zeros(2, np.float32))
    finally:
        env.close()
