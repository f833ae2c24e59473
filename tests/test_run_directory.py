"""Run directories through ``robotctl sim``: refusal, --force, --resume, kill -9 half-way, strict
JSON, files that follow the umask. Real SQLite files, real subprocesses and signals."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import sqlite3
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from robotctl.cli import main
from robotctl.common.atomic_files import read_extra
from robotctl.errors import ConfigError
from robotctl.learners import load_checkpoint
from robotctl.runs.build import build
from robotctl.runs.config import RunConfig, RunSpec
from robotctl.runs.store import RunStore
from robotctl.tasks import CentreConfig

REPO = Path(__file__).resolve().parents[1]
# a cheap learner (8 replays, not 128): these tests are about the files, not learning
CONFIG = "[run]\neval_episodes = 2\n[centre]\nsteps_per_episode = 50\n[wirefit]\nreplay = 8\n"
EPISODES = "10"


def strict_json(path: Path) -> dict:
    """Parse ``path`` refusing NaN and infinities (what strict JSON readers do)."""
    def refuse(name: str) -> None:
        raise ValueError(f"{path}: {name} is not JSON")
    return json.loads(path.read_text(), parse_constant=refuse)


def sim_args(tmp_path: Path, out: Path, *extra: str) -> list[str]:
    cfg = tmp_path / "run.toml"
    cfg.write_text(CONFIG)
    return ["sim", "--config", str(cfg), "--episodes", EPISODES, "--seed", "3", "--out",
            str(out), *extra]


def test_a_second_run_into_the_same_folder_is_refused_and_loses_nothing(tmp_path, capsys):
    out = tmp_path / "run"
    cfg = tmp_path / "short.toml"
    cfg.write_text("[run]\neval_episodes = 0\n[centre]\nsteps_per_episode = 5\n")
    args = ["sim", "--config", str(cfg), "--episodes", "2", "--out", str(out)]
    assert main(args) == 0
    before = (out / "summary.json").read_bytes()
    capsys.readouterr()
    assert main(args) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and str(out) in err and "--resume" in err and "--force" in err
    assert (out / "summary.json").read_bytes() == before
    assert main([*args, "--force"]) == 0
    assert strict_json(out / "summary.json")["complete"] is True


@pytest.mark.parametrize("make, match", [
    (lambda p: p.write_text("x"), "not a run directory"),
    (lambda p: None, "nothing to resume"),
])
def test_unusable_out_is_a_one_line_error_before_anything_runs(tmp_path, capsys, make, match):
    out = tmp_path / "out"
    make(out)
    extra = ["--resume"] if match == "nothing to resume" else []
    assert main(["sim", "--episodes", "1", "--out", str(out), *extra]) == 1
    err = capsys.readouterr().err.strip()
    assert match in err and str(out) in err and "\n" not in err


def test_an_unwritable_out_is_refused_before_anything_runs(capsys):
    assert main(["sim", "--episodes", "1", "--out", "/proc/robotctl-run"]) == 1
    err = capsys.readouterr().err.strip()
    assert "/proc/robotctl-run" in err and "\n" not in err


def test_kill_9_half_way_leaves_a_consistent_directory_and_resume_equals_an_uninterrupted_run(
        tmp_path):
    whole = tmp_path / "whole"
    assert main(sim_args(tmp_path, whole)) == 0
    expected = strict_json(whole / "summary.json")

    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "robotctl.cli", *sim_args(tmp_path, out)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    try:
        deadline = time.monotonic() + 120
        while not (out / "summary.json").exists() and time.monotonic() < deadline:
            time.sleep(0.002)
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    finally:
        proc.kill()
    summary = strict_json(out / "summary.json")
    kept = len(summary["episodes"])
    assert summary["complete"] is False and 1 <= kept < int(EPISODES)
    # the checkpoint is no older than the last finished episode and loads
    done = read_extra(out / "checkpoint.npz")["episodes"]
    assert done == kept or done == kept + 1  # killed between checkpoint and summary
    load_checkpoint(out / "checkpoint.npz")
    with sqlite3.connect(out / "run.db") as db:
        assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    with RunStore.open(out / "run.db") as store:
        episodes = store.episodes()
        rows = store.experiences()
    assert len(episodes) >= done
    # every experience of the finished episodes is there; at most the current one's are lost
    finished = sum(e["steps"] for e in episodes[:done])
    assert int((rows["episode"] < done).sum()) == finished
    assert [e["index"] for e in episodes[:done]] == list(range(done))

    assert main([*sim_args(tmp_path, out), "--resume"]) == 0
    resumed = strict_json(out / "summary.json")
    for s in (expected, resumed):
        s.pop("wall_s")
    assert resumed == expected
    with RunStore.open(out / "run.db") as store:
        assert store.counts()["experiences"] == expected["steps"]
    print(f"killed after {kept} episodes, checkpoint at {done}, "
          f"{len(rows['episode']) - finished} experiences of the unfinished episode dropped")


def test_resume_refuses_another_configuration(tmp_path, capsys):
    out = tmp_path / "run"
    cfg = tmp_path / "short.toml"
    cfg.write_text("[run]\neval_episodes = 0\n[centre]\nsteps_per_episode = 5\n")
    assert main(["sim", "--config", str(cfg), "--episodes", "1", "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["sim", "--episodes", "1", "--seed", "9", "--out", str(out), "--resume"]) == 1
    err = capsys.readouterr().err.strip()
    assert str(out) in err and "own configuration" in err
    # without flags it continues with the stored one: the run is already complete
    assert main(["sim", "--out", str(out), "--resume"]) == 0
    assert len(strict_json(out / "summary.json")["episodes"]) == 1


def test_a_run_recorded_before_a_table_or_key_existed_still_resumes(tmp_path, capsys):
    # an upgrade adds config tables and keys (the daemon resumes its run after one): the stored
    # config lacks them, and they take their defaults, as the older run had them
    out = tmp_path / "run"
    cfg = tmp_path / "short.toml"
    cfg.write_text("[run]\neval_episodes = 0\n[centre]\nsteps_per_episode = 5\n")
    assert main(["sim", "--config", str(cfg), "--episodes", "2", "--out", str(out)]) == 0
    with sqlite3.connect(out / "run.db") as db:
        stored = json.loads(db.execute("SELECT config FROM runs").fetchone()[0])
        del stored["corridor"], stored["explore"]["p_supervisor"]
        stored["run"]["episodes"] = 3
        db.execute("UPDATE runs SET config = ?", (json.dumps(stored),))
    capsys.readouterr()
    assert main(["sim", "--out", str(out), "--resume"]) == 0, capsys.readouterr().err
    assert len(strict_json(out / "summary.json")["episodes"]) == 3


def test_a_resume_compares_the_tables_the_run_uses_and_only_those(tmp_path):
    # the daemon resumes with its config file and this version's defaults: a default changed
    # in a table the run does not use (another task's) must not stop it; one it uses must
    config = RunConfig(run=RunSpec(episodes=1, eval_episodes=0),
                       centre=CentreConfig(steps_per_episode=5))
    out = tmp_path / "run"
    with build(config, out=out) as run:
        run.execute()

    def stored_with(table: str, key: str, value: float) -> None:
        with sqlite3.connect(out / "run.db") as db:
            stored = json.loads(db.execute("SELECT config FROM runs").fetchone()[0])
            stored[table][key] = value
            db.execute("UPDATE runs SET config = ?", (json.dumps(stored),))

    stored_with("wall", "forward_m", 0.03)  # an older version's wall task
    stored_with("daemon", "checkpoint_every", 7)
    longer = dataclasses.replace(config, run=dataclasses.replace(config.run, episodes=2))
    stored_with("run", "episodes", 2)
    with build(longer, out=out, resume=True) as run:
        assert len(run.execute()["episodes"]) == 2
    stored_with("wirefit", "lr", 0.5)  # the learner's own table: another run
    with pytest.raises(ConfigError, match=r"another configuration: wirefit\.lr \(0\.5 there"):
        build(longer, out=out, resume=True)


def test_every_file_a_run_writes_is_strict_json_and_follows_the_umask(tmp_path):
    out = tmp_path / "run"
    cfg = tmp_path / "short.toml"
    cfg.write_text("[run]\neval_episodes = 1\n[centre]\nsteps_per_episode = 5\n")
    old = os.umask(0o027)
    try:
        assert main(["sim", "--config", str(cfg), "--episodes", "2", "--out", str(out),
                     "--baseline", "random"]) == 0
    finally:
        os.umask(old)
    written = sorted(p for p in out.rglob("*") if p.is_file() and p.name != ".lock")
    assert {p.name for p in written} >= {"summary.json", "timing.json", "checkpoint.npz",
                                         "run.db", "learning_curve.png"}
    for path in written:
        if path.suffix == ".json":
            strict_json(path)
        assert stat.S_IMODE(path.stat().st_mode) == 0o640, path


def test_an_episode_that_starts_lost_is_written_as_null_not_nan(tmp_path):
    from robotctl.common.atomic_files import write_json
    from robotctl.loop.controller import EpisodeResult

    lost = EpisodeResult(index=0, steps=0, final_distance=float("nan"),
                         mean_distance=float("nan"), return_=0.0, outcome="lost",
                         explore_p=0.0, start="orientation 0 (0 deg)")
    row = lost.to_json()
    assert row["final_distance"] is None and row["mean_distance"] is None
    write_json(tmp_path / "s.json", {"episodes": [row], "odd": [float("inf")]})
    data = strict_json(tmp_path / "s.json")
    assert data == {"episodes": [row], "odd": [None]}
    again = EpisodeResult.from_json(row)
    assert again.final_distance != again.final_distance  # NaN again in memory
