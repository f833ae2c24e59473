"""``robotctl profile``: the figures' arithmetic, the phases, the report's shape, on the simulator,
a Khepera II emulator on a pty and the Thymio through the real aseba stack (with replayed camera
frames). Every check is structural or an exact inequality between measured times: no wall-time
thresholds."""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import sys
import threading
import time
from collections import deque
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from drivers import open_driver
from robotctl.cli import build_parser, main
from robotctl.common.atomic_files import strict
from robotctl.errors import ConfigError, DriverTimeout
from robotctl.learners.base import Experience, Learner
from robotctl.loop.controller import StepRecord
from robotctl.loop.env import LoopConfig
from robotctl.loop.learner_thread import LearnerThread
from robotctl.profiling import profiler
from robotctl.profiling.profiler import PacedClock, PhaseSamples, ProfileResult, profile
from robotctl.profiling.report import figures, report, table
from robotctl.runs.build import build
from robotctl.runs.config import RunConfig, RunSpec
from robotctl.tasks import CentreConfig
from robotctl.tasks.motion import Motion
from robotctl.vision import ColourClassifier
from tests.khepera_emulator import KheperaEmulator

CONTROL_STAGES = ("policy", "act", "capture", "classify", "observe", "offer")
ACTION_S = 0.02


def strict_json(text: str) -> dict:
    """Parse ``text``, failing on NaN or Infinity (which strict JSON does not have)."""
    def refuse(constant: str) -> None:
        raise AssertionError(f"{constant} in the JSON")
    return json.loads(text, parse_constant=refuse)


def profile_cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    rc = main(["profile", *args])
    out, err = capsys.readouterr()
    return rc, out, err


# -- the arithmetic, on made-up times --------------------------------------------------------
class FakeClockTime:
    """Stands in for ``time.monotonic`` in robotctl.profiling.profiler: returns the times it is
    given."""

    def __init__(self) -> None:
        self.now = 0.0

    def monotonic(self) -> float:
        return self.now

    def perf_counter(self) -> float:
        return self.now


def record(episode: int, step: int, sensed_at: float, *, learned: bool = False) -> StepRecord:
    e = Experience(np.zeros(2), np.zeros(2), 0.0, np.zeros(2))
    timings = {"policy": 1e-4, "act": 0.1, "capture": 2e-3, "classify": 3e-4, "observe": 1e-5,
               "offer": 1e-5}
    return StepRecord(episode, step, e, learned, 0.5, timings, sensed_at, {})


def fake_profiler(monkeypatch: pytest.MonkeyPatch, *, block_s: float, blocks: int = 1,
                  warmup: int = 0):
    clock = FakeClockTime()
    monkeypatch.setattr(profiler, "time", clock)
    motion = SimpleNamespace(command_times=deque(maxlen=64), moved_s=0.0)
    env = SimpleNamespace(config=LoopConfig(action_time_s=0.1, settle_time_s=0.05), motion=motion)
    thread = SimpleNamespace(updates_since=lambda learned: (learned, []))
    learner = SimpleNamespace(learning=False, last_swap_s=2e-6, thread=thread)
    return clock, motion, learner, profiler._Profiler(env, learner, block_s, blocks, warmup)


def test_loop_and_sensing_age_come_from_the_step_ends_and_the_next_command(monkeypatch):
    clock, motion, learner, p = fake_profiler(monkeypatch, block_s=100.0)
    # step 0 ends at 1.0; step 1 ends at 1.18, sensed at 1.17; step 2 commands at 1.184 and
    # 1.3, moves 0.1 s, senses at 1.36 and ends at 1.37: loop = 0.19 - (0.1 + 0.05) = 0.04,
    # sensing age = 1.184 - 1.17 = 0.014; step 3 (a steering task's turn and forward move)
    # moves 0.5 s and ends at 1.95: loop = 0.58 - (0.5 + 0.05) = 0.03
    for now, sensed, commands, moves in ((1.0, 0.99, [0.8], 0.1), (1.18, 1.17, [1.01], 0.1),
                                         (1.37, 1.36, [1.184, 1.3], 0.1),
                                         (1.95, 1.94, [1.38, 1.7], 0.5)):
        motion.command_times.extend(commands)
        motion.moved_s += moves
        clock.now = now
        p.hook(record(0, 0, sensed))
    s = p.samples["idle"]
    assert s.loop == pytest.approx([0.03, 0.04, 0.03])
    assert s.motion == pytest.approx([0.1, 0.1, 0.5])
    assert s.sensing_age == pytest.approx([0.014, 0.02])  # step 1's previous step was untimed
    assert s.swap == [2e-6] * 4
    assert s.stages["capture"] == [2e-3] * 4
    # a new episode: its first step has no previous step, so no loop and no sensing age
    p.episode_done(None)
    motion.command_times.append(2.0)
    clock.now = 2.1
    p.hook(record(1, 0, 2.05))
    assert len(s.loop) == 3 and len(s.sensing_age) == 2
    assert s.steps == 5 and s.episodes == {0, 1} and s.offered == 0


def run_fake_steps(clock, motion, learner, p, period_s: float) -> list[str]:
    """Steps of ``period_s`` until the profile finishes; returns the phase of each."""
    seen = []
    for k in range(1000):
        clock.now = period_s * (k + 1)
        motion.command_times.append(clock.now - 0.8 * period_s)
        seen.append(p.phase)
        try:
            p.hook(record(0, k, clock.now - 0.01, learned=learner.learning))
        except profiler._Finished:
            return seen
    pytest.fail("the profile never finished")


def test_phases_switch_after_phase_s_and_the_run_ends_after_both(monkeypatch):
    clock, motion, learner, p = fake_profiler(monkeypatch, block_s=1.0, warmup=2)
    p.begin()
    seen = run_fake_steps(clock, motion, learner, p, 0.25)
    # 1.0 s idle (steps ending at 0.25 .. 1.0), then 1.0 s busy (1.25 .. 2.0)
    assert seen == ["idle"] * 4 + ["busy"] * 4
    idle, busy = p.samples["idle"], p.samples["busy"]
    assert idle.steps == busy.steps == 4 and idle.counted == busy.counted == 2
    assert idle.offered == 0 and busy.offered == 4 and busy.accepted == 4
    assert len(idle.stages["act"]) == len(busy.stages["act"]) == 2  # warm-up left out
    assert len(idle.loop) == len(busy.loop) == 2 and len(busy.sensing_age) == 1
    assert idle.wall_s == pytest.approx(1.0) and busy.wall_s == pytest.approx(1.0)
    assert (idle.began, busy.began) == (0.0, 1.0)
    assert learner.learning


def test_blocks_alternate_idle_and_busy(monkeypatch):
    clock, motion, learner, p = fake_profiler(monkeypatch, block_s=0.5, blocks=3, warmup=1)
    p.begin()
    seen = run_fake_steps(clock, motion, learner, p, 0.25)
    assert seen == ["idle", "idle", "busy", "busy"] * 3
    idle, busy = p.samples["idle"], p.samples["busy"]
    assert idle.steps == busy.steps == 6 and idle.counted == busy.counted == 3
    assert idle.offered == 0 and busy.offered == 6
    assert idle.wall_s == pytest.approx(1.5) and busy.wall_s == pytest.approx(1.5)


def test_figures_are_percentiles_in_the_unit_asked_and_none_when_empty():
    samples = list(np.linspace(0.001, 0.1, 1000))
    f = figures(samples)
    assert f["count"] == 1000
    assert f["p50_ms"] == pytest.approx(np.percentile(samples, 50) * 1e3, abs=1e-4)
    assert f["p99.9_ms"] == pytest.approx(np.percentile(samples, 99.9) * 1e3, abs=1e-4)
    assert f["max_ms"] == pytest.approx(100.0)
    assert figures([2e-6, math.nan], "us") == {
        "p50_us": 2.0, "p90_us": 2.0, "p95_us": 2.0, "p99_us": 2.0, "p99.9_us": 2.0,
        "max_us": 2.0, "count": 1}
    empty = figures([])
    assert empty["count"] == 0 and all(v is None for k, v in empty.items() if k != "count")


def test_an_empty_profile_reports_nulls_in_strict_json_and_a_table():
    info = {"driver": "sim://x", "task": "centre", "learner": "wirefit", "action_time_s": 0.02,
            "settle_time_s": 0.0, "phase_s": 1.0, "warmup_steps": 5}
    empty = ProfileResult({"idle": PhaseSamples(), "busy": PhaseSamples()}, [], 0, 0, info)
    data = report(empty)
    text = json.dumps(data, allow_nan=False)
    assert strict_json(text)["loop"]["busy"]["p99_ms"] is None
    assert data["acceptance"]["met"] is False
    assert "loop - action" in table(data)
    assert strict({"a": [math.inf, 1.0], "b": math.nan}) == {"a": [None, 1.0], "b": None}


def test_paced_clock_lasts_the_time_asked_after_the_call_and_simulates_it():
    class Inner:
        def __init__(self) -> None:
            self.slept: list[float] = []

        def now(self) -> float:
            return sum(self.slept)

        def sleep(self, seconds: float) -> None:
            self.slept.append(seconds)

    inner = Inner()
    clock = PacedClock(inner)
    began = time.monotonic()
    clock.sleep(0.03)
    assert time.monotonic() - began >= 0.03  # a lower bound: what any sleep guarantees
    clock.sleep(0)
    assert inner.slept == [0.03] and clock.now() == 0.03


def test_only_the_busy_phase_learns_and_every_update_is_timed():
    config = RunConfig(run=RunSpec(clock="realtime"), loop=LoopConfig(action_time_s=ACTION_S),
                       centre=CentreConfig(steps_per_episode=2))
    with build(config) as run:
        # keeps only 3: the profile must take the timings between episodes (2 updates each)
        run.thread.update_times = deque(maxlen=3)
        learned_at: list[float] = []
        learn = run.learner.learn

        def timed_learn(e: Experience) -> None:
            learned_at.append(time.monotonic())
            learn(e)

        run.learner.learn = timed_learn  # the learner thread calls it through the instance
        result = profile(run, 1.0, warmup=0)
    idle, busy = result.phases["idle"], result.phases["busy"]
    assert idle.steps > 0 and busy.steps > 0
    assert idle.offered == 0 and busy.offered == busy.steps
    assert learned_at and len(learned_at) == result.learned == busy.accepted
    # nothing was learned in the idle phase, which lasted at least its half of the time
    assert idle.began + 0.5 <= busy.began <= min(learned_at)
    assert len(result.updates) == result.learned  # every update's timing, none twice
    assert result.info["paced_simulator"] is True


# -- the instrumentation: learner update times, holdoff, niceness, wheel command times -------
class ClockedLearner(Learner):
    """Records when each learn() began (``time.monotonic()``) and its thread's niceness."""

    kind = "clocked"

    def __init__(self) -> None:
        self.began: list[float] = []
        self.nice: list[int] = []

    def learn(self, experience: Experience) -> None:
        self.began.append(time.monotonic())
        self.nice.append(os.getpriority(os.PRIO_PROCESS, threading.get_native_id()))

    def snapshot(self):
        return len(self.began)

    def save(self, path, *, extra=None):
        """Nothing worth keeping."""


def wait_learned(thread: LearnerThread, n: int) -> None:
    deadline = time.monotonic() + 10
    while thread.learned < n:
        if time.monotonic() > deadline:
            pytest.fail(f"the learner did not learn {n} experiences")
        time.sleep(0.001)


def test_realtime_updates_wait_the_holdoff_run_nicer_and_are_timed():
    learner = ClockedLearner()
    e = Experience(np.zeros(2), np.zeros(2), 0.0, np.zeros(2))
    with LearnerThread(learner, lockstep=False, holdoff_s=0.05, nice=5) as thread:
        offered = []
        for k in range(3):
            offered.append(time.monotonic())
            assert thread.offer(e)
            wait_learned(thread, k + 1)
        updates = thread.recent_updates()
        assert thread.updates_since(1) == (3, updates[1:])
        assert thread.updates_since(3) == (3, [])
    # each update began no earlier than the holdoff after its offer (a lower bound only)
    assert all(b >= o + 0.05 for b, o in zip(learner.began, offered, strict=True))
    assert len(updates) == 3 and all(u.learn_s >= 0 and u.publish_s >= 0 for u in updates)
    assert thread.current() == 3
    mine = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    if sys.platform.startswith("linux"):
        assert learner.nice == [min(19, mine + 5)] * 3  # the learner thread's own, not ours


def test_lockstep_has_no_holdoff_and_keeps_its_priority():
    learner = ClockedLearner()
    with LearnerThread(learner, lockstep=True, holdoff_s=5.0, nice=10) as thread:
        assert (thread.holdoff_s, thread.nice) == (0.0, 0)
        thread.offer(Experience(np.zeros(2), np.zeros(2), 0.0, np.zeros(2)))  # no 5 s wait
    assert learner.nice == [os.getpriority(os.PRIO_PROCESS, threading.get_native_id())]


@pytest.mark.parametrize("kwargs", [{"holdoff_s": -0.1}, {"holdoff_s": math.nan}, {"nice": 20},
                                    {"nice": -1}])
def test_bad_learner_thread_settings_are_config_errors(kwargs):
    with pytest.raises(ConfigError):
        LearnerThread(ClockedLearner(), lockstep=False, **kwargs)


def test_motion_records_when_each_wheel_command_went_out():
    class Driver:
        url = "fake://"

        def __init__(self) -> None:
            self.sent: list[float] = []

        def set_wheels(self, left: float, right: float) -> None:
            self.sent.append(time.monotonic())

        def read(self):
            return None

    class Clock:
        def now(self) -> float:
            return 0.0

        def sleep(self, seconds: float) -> None:
            pass

    driver = Driver()
    motion = Motion(driver, Clock())
    assert motion.commanded_at is None
    motion.drive(0.5, 0.5, 0.1)
    motion.drive_until(0.2, 0.2, lambda reading: True, timeout_s=1.0)
    assert len(motion.command_times) == 2
    assert all(t >= s for t, s in zip(motion.command_times, driver.sent, strict=True))
    assert motion.commanded_at == motion.command_times[-1]
    for _ in range(100):
        motion.drive(0.1, 0.1, 0.1)
    assert len(motion.command_times) == Motion.KEPT_COMMANDS


def test_motion_counts_its_moves_time_timed_and_by_odometry():
    """``moved_s`` is what the profile takes out of a step: each timed move's seconds, and an
    odometry move's time from its command to its last reading (a timed-out one's too)."""

    class Driver:
        url = "fake://"

        def set_wheels(self, left: float, right: float) -> None:
            pass

        def read(self):
            return None

    class Clock:
        t = 0.0

        def now(self) -> float:
            return self.t

        def sleep(self, seconds: float) -> None:
            self.t += seconds

    motion = Motion(Driver(), Clock())
    motion.drive(0.5, 0.5, 0.3)
    assert motion.moved_s == pytest.approx(0.3)
    readings = iter(range(10))
    motion.drive_until(0.2, 0.2, lambda _: next(readings) == 3, timeout_s=1.0, poll_s=0.02)
    assert motion.moved_s == pytest.approx(0.3 + 4 * 0.02)
    with pytest.raises(DriverTimeout):
        motion.drive_until(0.2, 0.2, lambda _: False, timeout_s=0.1, poll_s=0.02)
    assert motion.moved_s == pytest.approx(0.38 + 0.1, abs=0.021)


# -- the command on the simulator -------------------------------------------------------------
def check_report(data: dict, action_s: float) -> None:
    """The structure every profile has, and the inequalities its times must satisfy."""
    for key in ("stages", "loop", "swap", "sensing_age", "phases", "learner_update", "machine",
                "acceptance", "driver"):
        assert key in data
    for name in CONTROL_STAGES:
        stage = data["stages"][name]
        for key in ("p50_ms", "p95_ms", "p99_ms"):
            assert isinstance(stage[key], float)
        assert stage["idle"]["count"] > 0 and stage["busy"]["count"] > 0
    for phase in ("idle", "busy"):
        loop = data["loop"][phase]
        assert loop["count"] > 0 and isinstance(loop["p50_ms"], float)
        assert loop["p50_ms"] <= loop["p90_ms"] <= loop["p99_ms"] <= loop["p99.9_ms"] <= (
            loop["max_ms"])
        age = data["sensing_age"][phase]
        assert age["count"] > 0
        assert 0 <= age["p50_ms"] <= age["max_ms"]
        # sensing and command lie between three step ends with an action's wait after the
        # first and before the last: the age is at most two loops (less than loop + action
        # while the loop is shorter than the action), whatever the machine's speed
        assert age["max_ms"] <= 2 * loop["max_ms"] + 1e-3
        assert data["swap"][phase]["count"] > 0
        assert data["swap"][phase]["p99_us"] >= data["swap"][phase]["p50_us"] > 0
    assert data["swap"]["p50_us"] is not None and data["swap"]["p99_us"] is not None
    assert data["phases"]["idle"]["offered"] == data["phases"]["idle"]["learned"] == 0
    busy = data["phases"]["busy"]
    assert busy["offered"] == busy["steps"] > 0
    assert busy["learned"] > 0 and busy["learned"] + busy["dropped"] == busy["offered"]
    assert data["learner_update"]["count"] > 0
    assert data["learner_update"]["learn"]["p50_ms"] > 0
    assert data["action_time_s"] == action_s
    assert data["clock"] == "realtime"


@pytest.fixture(scope="module")
def sim_profile(tmp_path_factory):
    folder = tmp_path_factory.mktemp("profile-sim")
    out, png = folder / "p.json", folder / "p.png"
    with contextlib.redirect_stdout(io.StringIO()) as stdout:
        rc = main(["profile", "--driver", "sim://centre?seed=1", "--learner", "wirefit",
                   "--seconds", "2", "--json", str(out), "--png", str(png)])
    return rc, out, png, stdout.getvalue()


def test_sim_profile_writes_strict_json_with_every_stage(sim_profile):
    rc, out, png, stdout = sim_profile
    assert rc == 0
    data = strict_json(out.read_text())
    check_report(data, ACTION_S)  # the simulator's default action time
    assert data["driver"] == "sim://centre?seed=1" and data["simulated"] is True
    assert "read" not in data["stages"]  # the centre task reads no sensor
    assert set(data["acceptance"]) >= {"loop_p99_ratio", "swap_p99_us", "met"}


def test_sim_profile_prints_a_table_and_draws_a_png(sim_profile):
    rc, out, png, stdout = sim_profile
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    lines = stdout.splitlines()
    for label in (*CONTROL_STAGES, "loop - action", "sensing age", "swap", "learner learn",
                  "learner publish"):
        assert any(line.startswith(label) for line in lines), label
    assert len(lines) <= 25  # one screen


def test_help_shows_an_example(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["profile", "--help"])
    out = capsys.readouterr().out
    assert "example: robotctl profile --driver" in out and "--json" in out


@pytest.mark.parametrize(("args", "needle"), [
    (["--driver", "warp://robot"], "unknown scheme 'warp'"),
    (["--driver", "sim://nowhere"], "unknown scenario 'nowhere'"),
    (["--seconds", "0"], "--seconds: expected a duration > 0 s"),
    (["--seconds", "-3"], "--seconds: expected a duration > 0 s"),
    (["--seconds", "nan"], "--seconds: expected a duration > 0 s"),
    (["--action-time", "0"], "--action-time"),
    (["--png", "{missing}/p.png"], "does not exist"),
    (["--seconds", "0.01"], "timed no whole control step"),
])
def test_bad_input_is_one_line_config_error(tmp_path, capsys, args, needle):
    out = tmp_path / "p.json"
    args = [a.replace("{missing}", str(tmp_path / "missing")) for a in args]
    rc, _, err = profile_cli(["--json", str(out), *args], capsys)
    assert rc == 1
    assert err.startswith("robotctl profile: error: ") and needle in err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_json_into_a_missing_folder_or_onto_a_folder_is_refused(tmp_path, capsys):
    for target in (tmp_path / "missing" / "p.json", tmp_path):
        rc, _, err = profile_cli(["--json", str(target)], capsys)
        assert rc == 1 and len(err.strip().splitlines()) == 1
        assert err.startswith(f"robotctl profile: error: --json {target}")


# -- real links with replayed frames ----------------------------------------------------------
@pytest.fixture(scope="module")
def replay_config(tmp_path_factory) -> Path:
    """A config for a real robot: replayed frames of the red patch and a classifier file."""
    folder = tmp_path_factory.mktemp("profile-frames")
    frames = folder / "frames"
    frames.mkdir()
    with open_driver("sim://centre?seed=5") as sim:
        for i in range(10):
            pose = (2.0 + 0.03 * i, 1.8 + 0.02 * i, 0.4 * i)
            (frames / f"{i:03d}.i420").write_bytes(sim.camera.renderer.render(pose).tobytes())
        ColourClassifier.fit(sim.calibration_samples(["red"])).save(folder / "red.npz")
    config = folder / "robot.toml"
    config.write_text(
        f'[run]\ncamera = "replay:{frames}"\nclassifier = "{folder / "red.npz"}"\n'
        f"[loop]\naction_time_s = {ACTION_S}\n"
    )
    return config


def test_profile_through_a_serial_khepera(replay_config, tmp_path, capsys):
    out = tmp_path / "p.json"
    with KheperaEmulator() as emu:
        rc, stdout, err = profile_cli(["--driver", emu.url(timeout_s=0.5), "--config",
                                       str(replay_config), "--seconds", "2", "--json", str(out)],
                                      capsys)
        speeds = emu.lines("D")
    assert rc == 0, err
    data = strict_json(out.read_text())
    check_report(data, ACTION_S)
    assert data["simulated"] is False and data["driver"].startswith("khepera+serial://")
    steps = data["phases"]["idle"]["steps"] + data["phases"]["busy"]["steps"]
    assert len(speeds) >= 2 * steps  # every step: its action, then the env's stop
    assert speeds[-1] == "D,0,0"  # the profile ends with the robot stopped
    assert "swap" in stdout


def test_profile_through_the_thymio_stack(replay_config, tmp_path, capsys):
    from tests.aseba_stack import running_stack

    out = tmp_path / "p.json"
    with running_stack(tmp_path / "aseba") as stack:
        rc, _, err = profile_cli(["--driver", stack.url(), "--config", str(replay_config),
                                  "--seconds", "6", "--json", str(out)], capsys)
        targets = stack.peer.get("motor.left.target") + stack.peer.get("motor.right.target")
    assert rc == 0, err
    data = strict_json(out.read_text())
    check_report(data, ACTION_S)
    assert data["driver"].startswith("thymio+dbus://session/thymio-II")
    assert targets == [0, 0]  # stopped at the end
