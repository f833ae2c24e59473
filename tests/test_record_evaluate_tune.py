"""``robotctl record``, ``evaluate`` and ``tune`` end to end: real run directories, a recording
killed by SIGKILL, a sweep stopped by SIGTERM and resumed, Dask against local processes, and every
bad input as one line and a non-zero exit.

The Dask tests need the ``cluster`` extra; without it they skip, or fail under
``ROBOTCTL_REQUIRE_COMPONENTS=1`` (CI).
"""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from robotctl.cli import build_parser, main
from robotctl.runs.store import RunStore
from tests.components import missing

REPO = Path(__file__).resolve().parents[1]


def require_dask() -> None:
    if importlib.util.find_spec("distributed") is None:
        missing("dask[distributed] missing; install with: pip install -e '.[cluster]'")


def cli(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "robotctl.cli", *args], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(REPO)})


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("rec") / "random300"
    assert main(["record", "--samples", "300", "--seed", "1", "--out", str(out)]) == 0
    return out


def test_record_writes_an_ordinary_run_directory_of_n_random_transitions(recorded):
    with RunStore.open(recorded / "run.db") as store:
        info, counts, rows = store.run_info(), store.counts(), store.experiences()
        episodes = store.episodes()
    assert counts["experiences"] == 300
    assert info["config"]["run"]["learner"] == "random" and info["seed"] == 1
    assert "numpy" in info["versions"]
    # the finished episodes are rows; the last one, cut at --samples, has experiences only
    assert sum(e["steps"] for e in episodes) < 300
    assert rows["episode"].max() == len(episodes)
    assert rows["action"].min() < -0.9 and rows["action"].max() > 0.9  # uniform in [-1, 1]
    assert (recorded / "summary.json").exists()


def test_evaluate_writes_the_curve_json_and_png(recorded, tmp_path, capsys):
    out = tmp_path / "raster.json"
    assert main(["evaluate", "--data", str(recorded), "--learner", "raster", "--repeats", "3",
                 "--every", "10", "--workers", "1", "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    assert {"guess_error", "curve_mean", "curve_var", "crossing_sample"} <= set(r)
    assert r["train"] == 270 and r["test"] == 30 and r["samples"][:2] == [10, 20]
    assert r["samples"][-1] == 270 and len(r["curve_mean"]) == len(r["curve_var"]) == 27
    below = [s for s, m in zip(r["samples"], r["curve_mean"], strict=True)
             if m < r["guess_error"]]
    assert r["crossing_sample"] == (below[0] if below else None)
    png = out.with_suffix(".png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "guessing line" in capsys.readouterr().out
    # the same seed gives the same numbers on two processes
    again = tmp_path / "again.json"
    assert main(["evaluate", "--data", str(recorded), "--learner", "raster", "--repeats", "3",
                 "--every", "10", "--workers", "2", "--json", str(again)]) == 0
    r2 = json.loads(again.read_text())
    for k in ("guess_error", "curve_mean", "curve_var", "crossing_sample"):
        assert r2[k] == r[k]
    both = tmp_path / "both.png"
    assert main(["plot", "errors", str(out), str(again), "--out", str(both)]) == 0
    assert both.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    capsys.readouterr()
    assert main(["plot", "errors", str(png), "--out", str(tmp_path / "x.png")]) == 1
    assert "not a readable robotctl evaluate result" in capsys.readouterr().err


def test_a_recording_killed_by_sigkill_leaves_a_store_evaluate_reads(tmp_path):
    out = tmp_path / "killed"
    proc = cli("record", "--samples", "100000", "--seed", "2", "--out", str(out))
    try:
        deadline = time.monotonic() + 120
        count = 0
        while count < 150 and time.monotonic() < deadline:
            time.sleep(0.2)
            if (out / "run.db").exists():
                try:
                    with RunStore.open(out / "run.db") as store:
                        count = store.counts()["experiences"]
                except Exception:  # the schema may not be committed yet
                    count = 0
        assert proc.poll() is None, "the recording ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    finally:
        proc.kill()
        proc.communicate()
    assert proc.returncode == -signal.SIGKILL
    result = tmp_path / "k.json"
    assert main(["evaluate", "--data", str(out), "--learner", "raster", "--repeats", "2",
                 "--every", "20", "--workers", "1", "--json", str(result)]) == 0
    r = json.loads(result.read_text())
    assert r["transitions"] >= 150 and r["guess_error"] > 0


TUNE = ("--learner", "raster", "--iterations", "12", "--repeats", "4", "--seed", "1")


def history_of(path: Path) -> list[dict]:
    return json.loads(path.read_text())["history"]


def test_a_tune_stopped_half_way_resumes_from_its_history(recorded, tmp_path):
    whole = tmp_path / "whole.json"
    assert main(["tune", "--data", str(recorded), *TUNE, "--workers", "1",
                 "--json", str(whole)]) == 0
    expected = json.loads(whole.read_text())

    out = tmp_path / "stopped.json"
    state = tmp_path / "stopped.state.json"
    proc = cli("tune", "--data", str(recorded), *TUNE, "--workers", "1", "--json", str(out))
    try:
        deadline = time.monotonic() + 120
        done = 0
        while done < 4 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
            if state.exists():
                done = len(history_of(state))
        assert proc.poll() is None, "the sweep ended before it could be stopped"
        proc.send_signal(signal.SIGTERM)
        proc.wait(60)
    finally:
        proc.kill()
        proc.communicate()
    assert proc.returncode == 143 and not out.exists()
    kept = history_of(state)
    assert 4 <= len(kept) < 13
    assert kept == expected["history"][: len(kept)]

    assert main(["tune", "--data", str(recorded), *TUNE, "--workers", "1",
                 "--json", str(out)]) == 0
    resumed = json.loads(out.read_text())
    assert resumed["resumed_from"] == len(kept)
    # nothing of the first iterations is computed again
    assert resumed["evaluations"] == sum(not e["cached"] for e in resumed["history"][len(kept):])
    for key in ("best_params", "best_energy", "default_energy", "history"):
        assert resumed[key] == expected[key]
    assert len(resumed["history"]) == 13
    assert resumed["best_energy"] < resumed["default_energy"]


def test_tune_refuses_a_saved_sweep_of_other_arguments(recorded, tmp_path, capsys):
    out = tmp_path / "t.json"
    base = ["tune", "--data", str(recorded), "--learner", "raster", "--repeats", "2",
            "--workers", "1", "--json", str(out)]
    assert main([*base, "--iterations", "2"]) == 0
    capsys.readouterr()
    assert main([*base, "--iterations", "3"]) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "t.state.json: a sweep with other arguments (iterations 2 " \
        "there, 3 now); --force starts over" in err
    assert main([*base, "--iterations", "3", "--force"]) == 0
    assert len(json.loads(out.read_text())["history"]) == 4


def test_tune_on_a_dask_local_cluster_equals_local_processes(recorded, tmp_path):
    require_dask()
    args = ["--data", str(recorded), "--learner", "raster", "--iterations", "3", "--repeats",
            "2", "--seed", "1", "--workers", "2"]
    assert main(["tune", *args, "--json", str(tmp_path / "local.json")]) == 0
    assert main(["tune", *args, "--executor", "dask", "--json", str(tmp_path / "dask.json")]) == 0
    local, dask = (json.loads((tmp_path / f"{k}.json").read_text()) for k in ("local", "dask"))
    assert dask["executor"] == "dask" and local["executor"] == "local"
    for key in ("best_params", "best_energy", "default_energy", "history"):
        assert dask[key] == local[key]


def test_dask_missing_is_one_line_and_exit_2(recorded, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    code = main(["tune", "--data", str(recorded), "--learner", "raster", "--iterations", "1",
                 "--executor", "dask", "--json", str(tmp_path / "t.json")])
    assert code == 2
    assert capsys.readouterr().err.strip() == (
        "robotctl tune: --executor dask needs the 'cluster' extra: pip install -e '.[cluster]'")


def empty_run(path: Path) -> Path:
    path.mkdir()
    RunStore.create(path / "run.db", config={}, seed=0, versions={}).close()
    return path


@pytest.mark.parametrize("command", ["evaluate", "tune"])
@pytest.mark.parametrize("make, extra, match", [
    (lambda t: t / "nowhere", (), "nowhere: no such folder"),
    (lambda t: t, (), "not a run directory (no run.db)"),
    (lambda t: empty_run(t / "empty"), (), "holds no experiences"),
    (None, ("--repeats", "0"), "--repeats: expected an integer >= 1, got 0"),
])
def test_bad_input_is_one_line_and_exit_1(recorded, tmp_path, capsys, command, make, extra,
                                          match):
    data = make(tmp_path) if make is not None else recorded
    more = ("--iterations", "1") if command == "tune" else ()
    code = main([command, "--data", str(data), "--learner", "raster", *more, *extra,
                 "--json", str(tmp_path / "out.json")])
    err = capsys.readouterr().err.strip()
    assert code == 1 and "\n" not in err and match in err, err


def test_a_bad_params_file_and_an_unknown_learner(recorded, tmp_path, capsys):
    params = tmp_path / "p.json"
    params.write_text('{"state_raster": 4, "neurons": 16}')
    code = main(["evaluate", "--data", str(recorded), "--learner", "raster", "--params",
                 str(params), "--json", str(tmp_path / "o.json")])
    err = capsys.readouterr().err.strip()
    assert code == 1 and "\n" not in err
    assert f"{params}: neurons: unknown parameter of raster" in err
    with pytest.raises(SystemExit) as e:
        main(["evaluate", "--data", str(recorded), "--learner", "random", "--json",
              str(tmp_path / "o.json")])
    assert e.value.code == 2
    assert "invalid choice: 'random'" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["record", "evaluate", "tune"])
def test_help_has_an_example(command, capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args([command, "--help"])
    assert f"example: robotctl {command} " in capsys.readouterr().out


@pytest.mark.parametrize("args, match", [
    (("record", "--samples", "0", "--out", "{tmp}/r"), "--samples: expected an integer >= 1"),
    (("tune", "--data", "{rec}", "--learner", "raster", "--iterations", "1", "--scheduler",
      "tcp://127.0.0.1:1", "--json", "{tmp}/t.json"), "--scheduler: only with --executor dask"),
    (("tune", "--data", "{rec}", "--learner", "raster", "--iterations", "0", "--json",
      "{tmp}/t.json"), "--iterations: expected an integer >= 1, got 0"),
    (("evaluate", "--data", "{rec}", "--learner", "raster", "--json", "{tmp}/no/o.json"),
     "folder {tmp}/no does not exist"),
])
def test_bad_options_are_one_line_and_exit_1(recorded, tmp_path, capsys, args, match):
    fill = {"tmp": str(tmp_path), "rec": str(recorded)}
    code = main([a.format(**fill) for a in args])
    err = capsys.readouterr().err.strip()
    assert code == 1 and "\n" not in err and match.format(**fill) in err, err
