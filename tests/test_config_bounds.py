"""Every duration, count and size in a run's config and on the command line has an upper bound a
robot could mean: nonsense is one line naming the file, table and key, before anything opens."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import typing
from pathlib import Path

import pytest

from robotctl.errors import ConfigError
from robotctl.runs.config import RunConfig, load_config

REPO = Path(__file__).resolve().parents[1]
HUGE = 2**63 - 1

# (table, key, value as TOML, what the message says is expected)
BEYOND = [
    ("loop", "action_time_s", "1e300", "a duration in (0, 3600] s"),
    ("loop", "action_time_s", "3600.5", "a duration in (0, 3600] s"),
    ("loop", "settle_time_s", "1e9", "a duration in [0, 3600] s"),
    ("run", "episodes", str(HUGE), "an integer in [1, 1000000]"),
    ("run", "eval_episodes", "1000001", "an integer in [0, 1000000]"),
    ("run", "seed", "-1", "an integer in [0, 2**63 - 1]"),
    ("run", "image_size", "[16384, 240]", "up to 8192"),
    ("centre", "steps_per_episode", str(HUGE), "an integer in [1, 1000000]"),
    ("centre", "orientations", "100000", "an integer in [1, 360]"),
    ("corridor", "steps_per_episode", "1000001", "an integer in [1, 1000000]"),
    ("corridor", "move_timeout_s", "1e9", "a number in (0, 3600] s"),
    ("corridor", "stop_s", "1e300", "a number in (0, 3600] s"),
    ("corridor", "poll_s", "7200.0", "a number in (0, 3600] s"),
    ("corridor", "step_time_s", "1e12", "a number in (0, 3600] s"),
    ("corridor", "forward_m", "1e6", "a number in (0, 10] m"),
    ("corridor", "scale", "1e6", "a number in (0, 10]"),
    ("obstacle", "steps_per_episode", str(HUGE), "an integer in [1, 1000000]"),
    ("obstacle", "forward_m", "1e300", "a distance in (0, 10] m"),
    ("obstacle", "wheel_base_m", "1e300", "a distance in (0, 10] m"),
    ("wall", "max_speed_mps", "1e300", "a speed in (0, 10] m/s"),
    ("wirefit", "hidden", "[10000000000]", "1 to 8 widths in [1, 1024]"),
    ("wirefit", "hidden", "[8, 8, 8, 8, 8, 8, 8, 8, 8]", "1 to 8 widths in [1, 1024]"),
    ("wirefit", "n_wires", "10000000000", "an integer in [1, 256]"),
    ("wirefit", "replay_capacity", "10000000000", "an integer in [1, 1000000]"),
    ("wirefit", "replay", "10000000000", "an integer in [0, 10000]"),
    ("wirefit", "batch_size", "10000000000", "an integer in [1, 10000]"),
    ("wirefit", "backprop_iters", "10000000000", "an integer in [1, 1000]"),
    ("rbf", "max_units", "10000000000", "an integer in [1, 100000]"),
    ("raster", "state_bins", "[10000000000]", "counts in [1, 10000]"),
    ("raster", "action_bins", "[100000]", "counts in [1, 10000]"),
    ("explore", "decay_episodes", str(HUGE), "an integer in [0, 1000000]"),
    ("daemon", "reset_timeout_s", "1e300", "a duration in [0, 86400] s"),
    ("daemon", "reconnect_min_s", "1e9", "a duration in (0, 3600] s"),
    ("daemon", "reconnect_max_s", "1e9", "a duration in [reconnect_min_s, 3600] s"),
    ("daemon", "checkpoint_every", str(HUGE), "an integer in [1, 1000000]"),
]


@pytest.mark.parametrize(("table", "key", "value", "expected"), BEYOND,
                         ids=[f"{t}.{k}={v[:12]}" for t, k, v, _ in BEYOND])
def test_a_value_beyond_its_bound_is_one_line_naming_file_table_and_key(
        tmp_path, table, key, value, expected):
    cfg = tmp_path / "run.toml"
    cfg.write_text(f"[{table}]\n{key} = {value}\n")
    with pytest.raises(ConfigError) as err:
        load_config(cfg)
    message = str(err.value)
    assert message.startswith(f"{cfg}: line 2: {table}.{key}: expected "), message
    assert expected in message and ", got " in message
    assert "\n" not in message


def test_the_bounds_admit_what_a_robot_means():
    text = "\n".join([
        "[run]", "episodes = 1000000", f"seed = {HUGE}", "image_size = [3840, 2160]",
        "[loop]", "action_time_s = 3600.0", "settle_time_s = 3600.0",
        "[centre]", "steps_per_episode = 1000000",
        "[wirefit]", "hidden = [1024, 1024]", "replay_capacity = 1000000",
        "[daemon]", "reset_timeout_s = 86400.0", "checkpoint_every = 1000000",
    ])
    path = Path(os.environ.get("TMPDIR", "/tmp")) / f"bounds-{os.getpid()}.toml"
    try:
        path.write_text(text + "\n")
        config = load_config(path)
    finally:
        path.unlink(missing_ok=True)
    assert config.run.seed == HUGE and config.loop.action_time_s == 3600.0
    assert isinstance(config, RunConfig)


@pytest.mark.parametrize(("args", "complaint"), [
    (["--seed", str(2**64)], f"--seed: expected an integer in [0, 2**63 - 1], got {2**64}"),
    (["--seed", "-1"], "--seed: expected an integer in [0, 2**63 - 1], got -1"),
    (["--episodes", str(HUGE)], f"--episodes: expected an integer in [1, 1000000], got {HUGE}"),
    (["--eval-episodes", "10000000"],
     "--eval-episodes: expected an integer in [0, 1000000], got 10000000"),
])
def test_sim_flags_beyond_their_bounds_are_one_line_and_nothing_is_created(
        tmp_path, args, complaint):
    out = tmp_path / "run"
    p = subprocess.run([sys.executable, "-m", "robotctl.cli", "sim", "--out", str(out), *args],
                       capture_output=True, text=True, cwd=tmp_path, timeout=120,
                       env={**os.environ, "PYTHONPATH": str(REPO)})
    assert p.returncode == 1 and p.stderr.strip() == f"robotctl sim: error: {complaint}"
    assert not out.exists()


def test_sim_with_an_action_time_of_1e300_is_one_line_before_anything_opens(tmp_path):
    cfg = tmp_path / "run.toml"
    cfg.write_text("[loop]\naction_time_s = 1e300\n")
    out = tmp_path / "run"
    p = subprocess.run([sys.executable, "-m", "robotctl.cli", "sim", "--config", str(cfg),
                        "--out", str(out)], capture_output=True, text=True, cwd=tmp_path,
                       timeout=120, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert p.returncode == 1
    assert p.stderr.strip() == (f"robotctl sim: error: {cfg}: line 2: loop.action_time_s: "
                                "expected a "
                                "duration in (0, 3600] s, got 1e+300")
    assert not out.exists()


def test_a_raster_table_beyond_ten_million_entries_is_refused_before_it_is_allocated():
    from robotctl.learners.table import RasterConfig, RasterLearner

    config = RasterConfig(state_bins=(10_000,), action_bins=(100,))  # 10^4 * 100^2 = 10^8
    with pytest.raises(ConfigError, match=r"raster.state_bins: expected a table of at most "
                                          r"10000000 entries .*, got 100000000"):
        RasterLearner(state_dim=1, action_dim=2, config=config)
    RasterLearner(state_dim=1, action_dim=2, config=RasterConfig(state_bins=(1000,),
                                                                 action_bins=(100,)))


def _numeric_keys(cls: type, prefix: tuple[str, ...] = ()):
    """(table, key, type) of every int, float or tuple-of-numbers field under ``cls``."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        kind = hints[f.name]
        if dataclasses.is_dataclass(kind):
            yield from _numeric_keys(kind, (*prefix, f.name))
        elif prefix and kind in (int, float, tuple[int, ...], tuple[float, ...]):
            yield ".".join(prefix), f.name, kind


# Not a duration, count or size: values in reward units, learning-rate-like constants and state
# bounds, which only need to be finite (each is checked for that).
UNBOUNDED = {
    "centre.lost_penalty", "corridor.goal_reward", "wirefit.lr", "wirefit.smoothing",
    "wirefit.eps", "wirefit.q_init", "wirefit.state_low", "wirefit.state_high",
    "raster.state_low", "raster.state_high", "raster.q_init", "rbf.sigma", "tabular.q_init",
    "explore.sigma", "explore.temperature", "upa.step", "upa.eps",
}
# [upa] (robotctl/reward/tuning.py) belongs to another room; its counts are reported there.
ELSEWHERE = {"upa.window", "upa.check_window", "upa.patience", "upa.max_iterations"}


def test_every_other_numeric_key_refuses_a_huge_value(tmp_path):
    huge = {int: str(HUGE), float: "1e300", tuple[int, ...]: f"[{HUGE}]",
            tuple[float, ...]: "[1e300]"}
    accepted, seen = [], 0
    for table, key, kind in _numeric_keys(RunConfig):
        name = f"{table}.{key}"
        if name in UNBOUNDED | ELSEWHERE or (name == "run.seed" and kind is int):
            continue  # run.seed's bound is 2**63 - 1 itself (a flag's larger one is refused)
        seen += 1
        cfg = tmp_path / "probe.toml"
        cfg.write_text(f"[{table}]\n{key} = {huge[kind]}\n")
        try:
            load_config(cfg)
        except ConfigError as e:
            assert f"{name}: expected " in str(e) and "\n" not in str(e)
        else:
            accepted.append(name)
    assert accepted == [] and seen >= 40
