"""End-to-end simulated runs through the command line: outputs, reproducibility, clocks."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from robotctl.cli import main
from robotctl.learners import load_checkpoint

SHORT = """
[run]
eval_episodes = 2
[centre]
steps_per_episode = 15
"""


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def sim(tmp_path: Path, name: str, *args: str, config: str = SHORT) -> dict:
    out = tmp_path / name
    cfg = write(tmp_path / f"{name}.toml", config)
    assert main(["sim", "--config", str(cfg), "--out", str(out), *args]) == 0
    return json.loads((out / "summary.json").read_text())


def is_png(path: Path) -> bool:
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 2000


def test_sim_writes_summary_plot_and_checkpoint(tmp_path):
    s = sim(tmp_path, "a", "--learner", "wirefit", "--episodes", "3", "--seed", "4",
            "--baseline", "random")
    assert (s["task"], s["learner"], s["seed"], s["clock"]) == ("centre", "wirefit", 4, "lockstep")
    assert len(s["episodes"]) == 3
    for e in s["episodes"]:
        assert {"index", "steps", "final_distance", "mean_distance", "return", "outcome",
                "explore_p"} <= set(e)
        assert 1 <= e["steps"] <= 15 and e["outcome"] in ("timeout", "lost")
        assert 0.0 <= e["final_distance"] < 0.75 and 0.0 <= e["explore_p"] <= 1.0
    steps = sum(e["steps"] for e in s["episodes"])
    assert s["experiences_offered"] == s["experiences_learned"] == steps
    assert is_png(tmp_path / "a" / "learning_curve.png")
    baseline = json.loads((tmp_path / "a" / "baseline-random" / "summary.json").read_text())
    assert baseline["learner"] == "random" and baseline["seed"] == 4

    ckpt = tmp_path / "a" / "checkpoint.npz"
    policy = load_checkpoint(ckpt).snapshot()
    assert policy.greedy(np.array([0.3, 0.6])).shape == (2,)
    png = tmp_path / "q.png"
    assert main(["plot", "value", "--checkpoint", str(ckpt), "--state", "0.3,0.6",
                 "--out", str(png)]) == 0
    assert is_png(png)


@pytest.mark.parametrize("learner", ["wirefit", "raster"])
def test_same_seed_same_summary_other_seed_differs(tmp_path, learner):
    runs = [sim(tmp_path, f"{learner}{i}", "--learner", learner, "--episodes", "2", "--seed", seed)
            for i, seed in enumerate(("7", "7", "8"))]
    for s in runs:
        s.pop("wall_s")
    assert runs[0] == runs[1]
    assert runs[0]["episodes"] != runs[2]["episodes"]


def test_realtime_learns_in_the_background_and_counts_drops(tmp_path):
    fast = SHORT + "[loop]\naction_time_s = 0.05\n"
    s = sim(tmp_path, "rt", "--clock", "realtime", "--episodes", "1", config=fast)
    assert s["clock"] == "realtime"
    assert s["experiences_offered"] == s["episodes"][0]["steps"]
    assert s["experiences_learned"] + s["experiences_dropped"] == s["experiences_offered"]
    assert s["experiences_learned"] >= 1

    # A learner far slower than the loop (a wide network, one update per replayed sample) drops.
    slow = (
        "[run]\neval_episodes = 2\n[centre]\nsteps_per_episode = 40\n[loop]\naction_time_s = 0.01\n"
        "[wirefit]\nhidden = [1024, 1024]\nreplay = 64\nbatch_size = 1\n"
    )
    s = sim(tmp_path, "rt_slow", "--clock", "realtime", "--episodes", "1", config=slow)
    assert s["experiences_dropped"] > 0
    assert s["experiences_learned"] + s["experiences_dropped"] == s["experiences_offered"]


@pytest.mark.parametrize("text, match", [
    ("[loop]\naction_time = 1\n", "loop.action_time: unknown key"),
    ("[wirefit]\nlr = 'fast'\n", "wirefit.lr: expected a number"),
    ("[centre\n", "not valid TOML"),
])
def test_bad_config_is_one_line_error(tmp_path, capsys, text, match):
    cfg = write(tmp_path / "bad.toml", text)
    assert main(["sim", "--config", str(cfg), "--out", str(tmp_path / "x")]) == 1
    err = capsys.readouterr().err.strip()
    assert match in err and str(cfg) in err and "\n" not in err


@pytest.mark.parametrize("text, key", [
    ("[loop]\naction_time_s = 0\n", "loop.action_time_s"),
    ("[loop]\naction_time_s = -0.5\n", "loop.action_time_s"),
    ("[centre]\nsteps_per_episode = 0\n", "centre.steps_per_episode"),
    ("[centre]\nstart_distance = -0.1\n", "centre.start_distance"),
    ("[centre]\nstart_distance = 3\n", "centre.start_distance"),
    ("[centre]\norientations = 0\n", "centre.orientations"),
    ("[centre]\nlost_penalty = -1\n", "centre.lost_penalty"),
    ("[centre]\nlost_penalty = nan\n", "centre.lost_penalty"),
    ("[centre]\ncolour = \"blue\"\n", "centre.colour"),
    ("[wirefit]\nq_init = nan\n", "wirefit.q_init"),
    ("[explore]\nepsilon = 1.5\n", "explore.epsilon"),
    ("[run]\nseed = -1\n", "run.seed"),
    ("[run]\ncamera = \"picamera2\"\n", "run.classifier"),
])
def test_values_that_make_no_sense_name_the_file_and_key_once(tmp_path, capsys, text, key):
    cfg = write(tmp_path / "bad.toml", text)
    out = tmp_path / "x"
    assert main(["sim", "--config", str(cfg), "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("robotctl sim: error: ")
    assert err.count(str(cfg)) == 1 and err.count(key) == 1, err
    assert not (out / "summary.json").exists()


@pytest.mark.parametrize("args, match", [
    (["--seed", "-1"], "--seed: expected an integer in [0, 2**63 - 1], got -1"),
    (["--episodes", "0"], "--episodes: expected an integer in [1, 1000000], got 0"),
])
def test_bad_flags_are_one_line_errors(tmp_path, capsys, args, match):
    assert main(["sim", "--out", str(tmp_path / "x"), *args]) == 1
    err = capsys.readouterr().err.strip()
    assert err == f"robotctl sim: error: {match}"


def test_sigterm_mid_run_stops_cleanly_and_keeps_what_was_recorded(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "term"
    proc = subprocess.Popen(
        [sys.executable, "-m", "robotctl.cli", "sim", "--episodes", "200", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        cwd=Path(__file__).resolve().parents[1], env={**os.environ, "PYTHONPATH": "."},
    )
    try:
        deadline = time.monotonic() + 60
        while not (out / "summary.json").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert (out / "summary.json").exists(), "no episode finished within 60 s"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 143
    assert err.strip().splitlines()[-1] == "robotctl sim: terminated; motors stopped"
    assert "Traceback" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and 1 <= len(summary["episodes"]) < 200
    assert summary["experiences_learned"] >= sum(e["steps"] for e in summary["episodes"])
    load_checkpoint(out / "checkpoint.npz")
