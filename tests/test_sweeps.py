"""Many runs at once: the sweep runner's state file, and the experiments on every executor."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from robotctl.cli import main
from robotctl.errors import ConfigError
from robotctl.sweeps.executors import LocalExecutor
from robotctl.sweeps.runner import Job, run_jobs, state_path

ROOT = Path(__file__).resolve().parent.parent


def square(x: int, log: str, fail_at: int | None = None) -> dict:
    """A job: ``x`` squared (and NaN, which JSON cannot hold); appends ``x`` to ``log``."""
    if x == fail_at:
        raise RuntimeError(f"job {x} fails")
    with open(log, "a") as f:
        f.write(f"{x}\n")
    return {"x": x, "square": x * x, "nan": math.nan}


def jobs(log: Path, fail_at: int | None = None, n: int = 5) -> list[Job]:
    return [Job(f"x{x}", square, {"x": x, "log": str(log), "fail_at": fail_at})
            for x in range(n)]


def ran(log: Path) -> list[int]:
    return [int(line) for line in log.read_text().split()] if log.exists() else []


def test_a_sweep_cut_short_runs_only_the_jobs_not_yet_done(tmp_path):
    log, state = tmp_path / "log", state_path(tmp_path / "out.json")
    with pytest.raises(RuntimeError, match="job 3 fails"):
        run_jobs(jobs(log, fail_at=3), LocalExecutor(1), state=state, arguments={"n": 5})
    assert ran(log) == [0, 1, 2]
    assert sorted(json.loads(state.read_text())["results"]) == ["x0", "x1", "x2"]
    results = run_jobs(jobs(log), LocalExecutor(1), state=state, arguments={"n": 5})
    assert ran(log) == [0, 1, 2, 3, 4], "the three saved results are not run again"
    assert list(results) == ["x0", "x1", "x2", "x3", "x4"]
    assert results["x4"] == {"x": 4, "square": 16, "nan": None}
    fresh = run_jobs(jobs(tmp_path / "log2"), LocalExecutor(1))
    assert fresh == results, "a resumed sweep returns what an uninterrupted one does"


def test_a_state_of_other_arguments_is_refused_and_force_starts_over(tmp_path):
    log, state = tmp_path / "log", tmp_path / "s.state.json"
    run_jobs(jobs(log, n=2), LocalExecutor(1), state=state, arguments={"episodes": 3})
    with pytest.raises(ConfigError, match=r"s.state.json: a sweep with other arguments "
                                          r"\(episodes 3 there, 4 now\); --force starts over"):
        run_jobs(jobs(log, n=2), LocalExecutor(1), state=state, arguments={"episodes": 4})
    run_jobs(jobs(log, n=2), LocalExecutor(1), state=state, arguments={"episodes": 4},
             force=True)
    assert ran(log) == [0, 1, 0, 1]
    assert json.loads(state.read_text())["arguments"] == {"episodes": 4}
    state.write_text('{"arguments": [1, 2]')
    with pytest.raises(ConfigError, match="s.state.json: unreadable sweep state"):
        run_jobs(jobs(log, n=2), LocalExecutor(1), state=state, arguments={"episodes": 4})


def test_processes_give_the_same_results_in_the_order_of_the_jobs(tmp_path):
    with LocalExecutor(2) as two:
        parallel = run_jobs(jobs(tmp_path / "a", n=6), two)
    assert parallel == run_jobs(jobs(tmp_path / "b", n=6), LocalExecutor(1))
    assert sorted(ran(tmp_path / "a")) == list(range(6))


def _experiment(tmp_path: Path, name: str, *extra: str, runs: int = 2) -> dict:
    out = tmp_path / f"{name}.json"
    assert main(["experiment", "wall-following", "--runs", str(runs), "--episodes", "1",
                 "--json", str(out), *extra]) == 0
    result = json.loads(out.read_text())
    assert result.pop("wall_s") >= 0
    return result


@pytest.mark.x86_ci
def test_the_same_seeds_give_the_same_json_on_every_executor(tmp_path):
    one = _experiment(tmp_path, "one", "--workers", "1", runs=1)
    assert [r["test_moves"] for r in one["plain"]["details"]] == [400]
    assert _experiment(tmp_path, "two", "--workers", "2", runs=1) == one
    assert _experiment(tmp_path, "dask", "--executor", "dask", "--workers", "2", runs=1) == one


@pytest.mark.x86_ci
def test_an_interrupted_experiment_resumes_to_the_uninterrupted_json(tmp_path):
    out = tmp_path / "w.json"
    state = state_path(out)
    argv = [sys.executable, "-m", "robotctl.cli", "experiment", "wall-following", "--runs", "2",
            "--episodes", "1", "--workers", "1", "--json", str(out)]
    proc = subprocess.Popen(argv, cwd=ROOT, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    deadline = time.monotonic() + 60
    while not state.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    err = proc.communicate(timeout=60)[1]
    assert proc.returncode == 130, err
    assert "interrupted" in err.splitlines()[-1]
    saved = json.loads(state.read_text())["results"]
    assert 1 <= len(saved) < 4 and not out.exists()
    resumed = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=120,
                             env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert resumed.returncode == 0, resumed.stderr
    assert f"{len(saved)} from {state}" in resumed.stderr
    again = json.loads(out.read_text())
    again.pop("wall_s")
    assert again == _experiment(tmp_path, "fresh", "--workers", "1")


@pytest.mark.parametrize("argv, match", [
    (["--workers", "0"], "--workers: expected an integer >= 1, got 0"),
    (["--scheduler", "tcp://127.0.0.1:1"], "--scheduler: only with --executor dask"),
])
def test_executor_options_that_make_no_sense_are_one_line(tmp_path, capsys, argv, match):
    assert main(["experiment", "obstacle-avoidance", *argv, "--json",
                 str(tmp_path / "o.json")]) == 1
    err = capsys.readouterr().err.strip()
    assert match in err and "\n" not in err


def test_every_many_runs_command_takes_the_executor_options(capsys):
    for argv in (["experiment", "corridor"], ["experiment", "wall-following"],
                 ["experiment", "obstacle-avoidance"], ["experiment", "arm-bounds"], ["tune"]):
        with pytest.raises(SystemExit):
            main([*argv, "--help"])
        text = capsys.readouterr().out
        for option in ("--executor", "--workers", "--scheduler"):
            assert option in text, (argv, option)
