"""RunDirectory and RunStore against real SQLite files (and real processes for kill and lock)."""

from __future__ import annotations

import json
import math
import os
import select
import signal
import sqlite3
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from robotctl.errors import ConfigError, StoreError
from robotctl.runs.directory import RunDirectory
from robotctl.runs.store import SCHEMA_VERSION, RunStore

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def _create(path: Path, **config) -> RunStore:
    return RunStore.create(path, config=config, seed=7, versions={"robotctl": "0.1.0"})


def _add(store: RunStore, episode: int, step: int, *, ds: int = 2, da: int = 2, **kw) -> None:
    values = {
        "state": np.arange(ds, dtype=float) + step,
        "action": np.full(da, 0.5 * step),
        "reward": -float(step),
        "next_state": np.arange(ds, dtype=float) + step + 1,
        "done": False,
        "time_s": 0.1 * step,
        "learned": step % 3 != 0,
    }
    values.update(kw)
    store.add_experience(episode=episode, step=step, **values)


def _readline(proc: subprocess.Popen, timeout_s: float = 30.0) -> str:
    """One line of the child's stdout, or fail after ``timeout_s`` (with its stderr)."""
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    if not ready:
        proc.kill()
        pytest.fail(f"child said nothing in {timeout_s} s; stderr: {proc.stderr.read()}")
    line = proc.stdout.readline()
    if not line:
        pytest.fail(f"child exited {proc.wait(5)}; stderr: {proc.stderr.read()}")
    return line.strip()


def _spawn(code: str, *args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", code, *args],
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _one_line_naming(err: pytest.ExceptionInfo, path: Path) -> str:
    msg = str(err.value)
    assert "\n" not in msg
    assert str(path) in msg
    return msg


# -- RunStore -------------------------------------------------------------------------------


def test_round_trip_experiences_episodes_run_info_counts(tmp_path):
    db = tmp_path / "run.db"
    nan, inf = float("nan"), float("inf")
    with _create(db, task="centre", gain=0.5) as store:
        for step in range(4):
            _add(store, 0, step, ds=3, da=1)
        _add(store, 0, 4, ds=3, da=1, state=[nan, inf, -inf], reward=nan, done=True, time_s=nan)
        store.add_episode({"index": 0, "steps": 5, "return": -10.0, "outcome": "success"})
        for step in range(2):
            _add(store, 1, step, ds=3, da=1, learned=True)
        store.add_episode({"index": 1, "steps": 2, "final_distance": None, "outcome": "timeout"})
        store.flush()
        assert store.counts() == {"episodes": 2, "experiences": 7, "learned": 5, "dropped": 2}

    with RunStore.open(db) as store:
        info = store.run_info()
        assert info["config"] == {"task": "centre", "gain": 0.5}
        assert info["versions"] == {"robotctl": "0.1.0"}
        assert (info["seed"], info["schema"]) == (7, SCHEMA_VERSION)
        assert info["started"].endswith("+00:00")
        assert [e["index"] for e in store.episodes()] == [0, 1]
        assert store.episodes()[1] == {
            "index": 1, "steps": 2, "final_distance": None, "outcome": "timeout",
        }  # fmt: skip

        x = store.experiences()
        assert x["state"].shape == (7, 3) and x["next_state"].shape == (7, 3)
        assert x["action"].shape == (7, 1)
        assert x["episode"].tolist() == [0, 0, 0, 0, 0, 1, 1]
        assert x["step"].tolist() == [0, 1, 2, 3, 4, 0, 1]
        assert x["learned"].dtype == bool
        assert x["learned"].tolist() == [False, True, True, False, True, True, True]
        assert x["done"].tolist() == [False] * 4 + [True, False, False]
        assert math.isnan(x["state"][4, 0]) and x["state"][4, 1] == inf
        assert x["state"][4, 2] == -inf
        assert math.isnan(x["reward"][4]) and math.isnan(x["time_s"][4])
        np.testing.assert_array_equal(x["state"][3], [3.0, 4.0, 5.0])
        np.testing.assert_array_equal(x["action"][:4, 0], [0.0, 0.5, 1.0, 1.5])
        np.testing.assert_array_equal(x["reward"][:4], [0.0, -1.0, -2.0, -3.0])

        one = store.experiences(episode=1)
        assert one["step"].tolist() == [0, 1] and one["state"].shape == (2, 3)
        assert store.experiences(episode=9)["state"].shape == (0, 0)


def test_experience_vectors_are_copied_when_added(tmp_path):
    with _create(tmp_path / "run.db") as store:
        buf = np.zeros(2)
        _add(store, 0, 0, state=buf)
        buf[:] = 99.0  # the control loop reuses its buffer
        store.flush()
        np.testing.assert_array_equal(store.experiences()["state"][0], [0.0, 0.0])
        with pytest.raises(StoreError, match="1-D"):
            _add(store, 0, 1, state=np.zeros((2, 2)))


def test_add_experience_does_not_wait_for_the_writer(tmp_path):
    """With another connection holding the write lock the writer cannot commit anything; the
    10,000 adds must all return anyway, and flush then makes every row visible."""
    db = tmp_path / "run.db"
    n = 10_000
    with _create(db) as store:
        blocker = sqlite3.connect(db, isolation_level=None)
        blocker.execute("BEGIN IMMEDIATE")  # the writer now waits in its busy handler
        try:
            t0 = time.perf_counter()
            for step in range(n):
                _add(store, 0, step)
            adds_s = time.perf_counter() - t0
            assert store.counts()["experiences"] == 0  # every add returned before any commit
        finally:
            blocker.execute("ROLLBACK")
            blocker.close()
        t0 = time.perf_counter()
        store.flush()
        flush_s = time.perf_counter() - t0
        assert store.counts()["experiences"] == n
        assert store.experiences()["step"].tolist() == list(range(n))
    print(f"\n{n} adds {adds_s * 1e6 / n:.1f} us each; flush after the lock {flush_s:.3f} s")


def test_rows_are_committed_without_flush_within_the_batch_period(tmp_path):
    with _create(tmp_path / "run.db") as store:
        _add(store, 0, 0)
        deadline = time.monotonic() + 10.0
        while store.counts()["experiences"] == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert store.counts()["experiences"] == 1


def test_writer_failure_surfaces_in_flush_with_cause(tmp_path):
    store = _create(tmp_path / "run.db")
    _add(store, 0, 0)
    _add(store, 0, 0)  # same (episode, step): the batch cannot commit
    with pytest.raises(StoreError, match="run.db") as err:
        store.flush()
    assert isinstance(err.value.__cause__, sqlite3.IntegrityError)
    with pytest.raises(StoreError):
        _add(store, 0, 1)
    with pytest.raises(StoreError):
        store.close()
    store.close()  # idempotent, even after a failure
    assert store.closed


def test_truncate_drops_later_episodes_including_queued_rows(tmp_path):
    with _create(tmp_path / "run.db") as store:
        for ep in range(3):
            for step in range(5):
                _add(store, ep, step)
            store.add_episode({"index": ep})
        store.flush()
        _add(store, 3, 0)  # queued, not yet committed: truncate must drop it too
        store.truncate(2)
        assert store.counts()["episodes"] == 2
        assert sorted(set(store.experiences()["episode"].tolist())) == [0, 1]
        with pytest.raises(StoreError):
            store.truncate(-1)


def test_create_refuses_an_existing_file(tmp_path):
    db = tmp_path / "run.db"
    _create(db).close()
    with pytest.raises(StoreError) as err:
        _create(db)
    _one_line_naming(err, db)


def test_open_refuses_foreign_files(tmp_path):
    text = tmp_path / "notes.db"
    text.write_text("not a database at all, just some text " * 100)
    with pytest.raises(StoreError) as err:
        RunStore.open(text)
    _one_line_naming(err, text)

    other = tmp_path / "other.db"
    with sqlite3.connect(other) as conn:
        conn.execute("CREATE TABLE t (x)")
    with pytest.raises(StoreError, match="not a robotctl run store") as err:
        RunStore.open(other)
    _one_line_naming(err, other)

    newer = tmp_path / "newer.db"
    _create(newer).close()
    with sqlite3.connect(newer) as conn:
        conn.execute(f"PRAGMA user_version={SCHEMA_VERSION + 1}")
    with pytest.raises(StoreError, match="schema") as err:
        RunStore.open(newer)
    _one_line_naming(err, newer)

    with pytest.raises(StoreError):
        RunStore.open(tmp_path / "missing.db")
    assert not (tmp_path / "missing.db").exists()


def test_use_after_close_raises_and_close_is_idempotent(tmp_path):
    store = _create(tmp_path / "run.db")
    store.close()
    store.close()
    assert "closed" in repr(store)
    with pytest.raises(StoreError, match="closed"):
        _add(store, 0, 0)
    with pytest.raises(StoreError, match="closed"):
        store.counts()


_KILLED_WRITER = """
import sys, time
from pathlib import Path
import numpy as np
from robotctl.runs.store import RunStore

n = int(sys.argv[2])
store = RunStore.create(Path(sys.argv[1]), config={}, seed=1, versions={})

def add(ep, step):
    store.add_experience(episode=ep, step=step, state=np.array([ep, step], float),
                         action=np.array([0.5, -0.5]), reward=-1.0,
                         next_state=np.array([ep, step + 1], float), done=step == n - 1,
                         time_s=0.1 * step, learned=True)

for ep in range(3):
    for step in range(n):
        add(ep, step)
    store.add_episode({"index": ep, "steps": n})
    store.flush()
for step in range(n // 2):
    add(3, step)
print("ready", flush=True)
step, deadline = n // 2, time.monotonic() + 30
while time.monotonic() < deadline:  # keep the writer busy so the kill lands mid-batch
    add(3, step)
    step += 1
    time.sleep(0.0002)
"""


@pytest.mark.parametrize("wait_s", [0.0, 0.7])
def test_sigkill_loses_nothing_flushed_and_corrupts_nothing(tmp_path, wait_s):
    db, n = tmp_path / "run.db", 400
    proc = _spawn(_KILLED_WRITER, str(db), str(n))
    try:
        assert _readline(proc) == "ready"
        time.sleep(wait_s)  # 0.7 s > the batch period: part of episode 3 is committed
        proc.send_signal(signal.SIGKILL)
        assert proc.wait(10) == -signal.SIGKILL
    finally:
        proc.kill()
        proc.wait(10)
        proc.stdout.close()
        proc.stderr.close()

    with sqlite3.connect(db) as conn:
        assert conn.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    with RunStore.open(db) as store:
        assert [e["index"] for e in store.episodes()] == [0, 1, 2]
        for ep in range(3):
            x = store.experiences(ep)
            assert x["step"].tolist() == list(range(n))
            np.testing.assert_array_equal(x["state"][:, 1], np.arange(n))
        store.truncate(3)
        assert store.experiences(3)["step"].size == 0
        assert store.counts()["experiences"] == 3 * n


# -- RunDirectory ---------------------------------------------------------------------------


def test_run_directory_creates_missing_parents_and_locks(tmp_path):
    path = tmp_path / "a" / "b" / "run"
    with RunDirectory(path) as d:
        assert d.path == path and d.db_path == path / "run.db" and not d.resume
        assert path.is_dir()
        assert (path / ".lock").read_text().strip() == str(os.getpid())
        with pytest.raises(ConfigError, match="already open in this process") as err:
            RunDirectory(path)
        _one_line_naming(err, path)
    assert d.closed
    d.close()
    RunDirectory(path).close()  # the lock went with close()


def test_run_directory_refuses_a_file(tmp_path):
    path = tmp_path / "run"
    path.write_text("x")
    with pytest.raises(ConfigError, match="is a file, not a run directory") as err:
        RunDirectory(path)
    _one_line_naming(err, path)


def _make_run(path: Path, episodes: int) -> None:
    path.mkdir(parents=True, exist_ok=True)
    with _create(path / "run.db") as store:
        for i in range(episodes):
            store.add_episode({"index": i})
    (path / "summary.json").write_text(json.dumps({"episodes": [{}] * episodes}))


def test_run_directory_refuses_another_run(tmp_path):
    path = tmp_path / "run"
    _make_run(path, 3)
    with pytest.raises(ConfigError) as err:
        RunDirectory(path)
    msg = _one_line_naming(err, path)
    started = RunStore.open(path / "run.db")
    try:
        assert f"started {started.run_info()['started']}, 3 episodes" in msg
    finally:
        started.close()
    assert "use --resume to continue it or --force to replace it" in msg


@pytest.mark.parametrize("name", ["summary.json", "checkpoint.npz"])
def test_run_directory_refuses_a_run_without_run_db(tmp_path, name):
    path = tmp_path / "run"
    path.mkdir()
    (path / name).write_text(json.dumps({"episodes": [{}, {}]}))
    with pytest.raises(ConfigError, match="holds a run") as err:
        RunDirectory(path)
    _one_line_naming(err, path)


def test_run_directory_accepts_unknown_files(tmp_path):
    path = tmp_path / "run"
    path.mkdir()
    (path / "notes.txt").write_text("mine")
    RunDirectory(path).close()


def test_force_removes_only_the_runs_files(tmp_path):
    path = tmp_path / "run"
    _make_run(path, 2)
    run_files = ["checkpoint.npz", "timing.json", "curve.png", "run.db-wal", "run.db-shm"]
    for name in run_files:
        (path / name).write_bytes(b"old")
    (path / "notes.txt").write_text("mine")
    (path / "photos").mkdir()
    (path / "photos" / "robot.png").write_bytes(b"mine")
    (path / "dir.png").mkdir()  # a folder, even if it looks like a plot
    everything = sorted(p.name for p in path.iterdir())
    with RunDirectory(path, force=True) as directory:
        # the constructor only checks and locks: --force deletes in clear(), once the run's
        # driver, task and learner have been made
        assert sorted(p.name for p in path.iterdir()) == sorted([".lock", *everything])
        directory.clear()
        left = sorted(p.name for p in path.iterdir())
    assert left == [".lock", "dir.png", "notes.txt", "photos"]
    assert (path / "photos" / "robot.png").read_bytes() == b"mine"


def test_resume_keeps_the_run(tmp_path):
    path = tmp_path / "run"
    _make_run(path, 2)
    with RunDirectory(path, resume=True) as d:
        assert d.resume
        with RunStore.open(d.db_path) as store:
            assert store.counts()["episodes"] == 2


def test_resume_of_nothing(tmp_path):
    for path in (tmp_path / "missing", tmp_path):
        (tmp_path / "summary.json").write_text("{}")  # no run.db: nothing to resume
        with pytest.raises(ConfigError, match="nothing to resume in") as err:
            RunDirectory(path, resume=True)
        _one_line_naming(err, path)
    assert not (tmp_path / "missing").exists()


def test_resume_and_force_together(tmp_path):
    path = tmp_path / "run"
    _make_run(path, 1)
    with pytest.raises(ConfigError, match="--resume and --force") as err:
        RunDirectory(path, resume=True, force=True)
    _one_line_naming(err, path)
    assert (path / "run.db").exists()


def test_unwritable_directory_even_for_root():
    """procfs refuses new files to root too, so this holds when CI runs as root."""
    with pytest.raises(ConfigError, match="not writable") as err:
        RunDirectory(Path("/proc"))
    _one_line_naming(err, Path("/proc"))
    parent_fails = Path("/proc/robotctl-no-such-dir/run")
    with pytest.raises(ConfigError, match="cannot create run directory") as err:
        RunDirectory(parent_fails)
    _one_line_naming(err, parent_fails)


_LOCK_HOLDER = """
import sys, time
from pathlib import Path
from robotctl.runs.directory import RunDirectory
d = RunDirectory(Path(sys.argv[1]))
print("locked", flush=True)
time.sleep(60)
"""


def test_second_process_is_refused_until_the_first_dies(tmp_path):
    path = tmp_path / "run"
    proc = _spawn(_LOCK_HOLDER, str(path))
    try:
        assert _readline(proc) == "locked"
        with pytest.raises(ConfigError) as err:
            RunDirectory(path)
        msg = _one_line_naming(err, path)
        assert f"in use by another robotctl process (pid {proc.pid})" in msg
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        proc.kill()
        proc.wait(10)
        proc.stdout.close()
        proc.stderr.close()
    RunDirectory(path).close()  # flock died with the process


# -- measurement (printed, not asserted) ------------------------------------------------------


def test_measure_add_cost_and_writer_throughput(tmp_path):
    n = 20_000
    state, action = np.array([0.1, 0.2]), np.array([0.3, -0.3])
    with _create(tmp_path / "run.db") as store:
        per_call = []
        t_start = time.perf_counter()
        for step in range(n):
            t0 = time.perf_counter_ns()
            store.add_experience(
                episode=0, step=step, state=state, action=action, reward=-1.0,
                next_state=state, done=False, time_s=0.01 * step, learned=True,
            )  # fmt: skip
            per_call.append(time.perf_counter_ns() - t0)
        store.flush()
        total_s = time.perf_counter() - t_start
        assert store.counts()["experiences"] == n
    # Writer alone: queue rows while a lock stops it, then time the drain (an upper bound: it
    # includes up to ~0.1 s of SQLite's busy-handler sleep before the writer notices the release).
    m = 100_000
    with _create(tmp_path / "alone.db") as store:
        blocker = sqlite3.connect(tmp_path / "alone.db", isolation_level=None)
        blocker.execute("BEGIN IMMEDIATE")
        for step in range(m):
            store.add_experience(
                episode=0, step=step, state=state, action=action, reward=-1.0,
                next_state=state, done=False, time_s=0.01 * step, learned=True,
            )  # fmt: skip
        blocker.execute("ROLLBACK")
        blocker.close()
        t0 = time.perf_counter()
        store.flush()
        alone_s = time.perf_counter() - t0
    median_us = statistics.median(per_call) / 1000
    p99_us = sorted(per_call)[int(0.99 * n)] / 1000
    print(
        f"\nadd_experience (2-D state/action): median {median_us:.1f} us, p99 {p99_us:.1f} us"
        f" on the caller; {n} rows added+committed in {total_s:.3f} s = {n / total_s:,.0f} rows/s;"
        f" writer alone {m} rows in {alone_s:.3f} s = {m / alone_s:,.0f} rows/s"
    )


def test_interventions_round_trip_truncate_and_absent_table(tmp_path):
    with _create(tmp_path / "run.db") as store:
        store.flush()
        assert store.interventions() == []  # no table until the first one
        store.truncate(0)  # nor does truncate need it
        for episode in (0, 1):
            _add(store, episode, 0)
            store.add_intervention(episode=episode, step=0, kind="veto", action=[0.25])
        store.add_intervention(episode=0, step=0, kind="reward", action=[-0.75], value=-100.0)
        with pytest.raises(StoreError, match="kind 'nudge'"):
            store.add_intervention(episode=0, step=0, kind="nudge", action=[0.0])
        store.truncate(1)
        acts = store.interventions()
    assert [(a["episode"], a["kind"], a["value"]) for a in acts] == [
        (0, "reward", -100.0), (0, "veto", None)]
    assert acts[1]["action"].tolist() == [0.25]
