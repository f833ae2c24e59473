"""Nothing recorded is lost and nothing outside the run directory is written: resumes without a
checkpoint, --force with a bad config, failed starts, planted symlinks, a full disk. Through the
real command line in a subprocess where the user meets it; real SQLite files, real symlinks."""

from __future__ import annotations

import dataclasses
import os
import resource
import signal
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from robotctl.errors import CheckpointError
from robotctl.runs.build import build
from robotctl.runs.checkpoints import keep_previous
from robotctl.runs.config import load_config
from robotctl.runs.store import RunStore

REPO = Path(__file__).resolve().parents[1]
CONFIG = "[run]\neval_episodes = 0\n[centre]\nsteps_per_episode = 10\n[wirefit]\nreplay = 8\n"


def cli(tmp_path: Path, out: Path, *extra: str, config: str = CONFIG, episodes: int = 3,
        limit_bytes: int | None = None) -> subprocess.CompletedProcess:
    """``python -m robotctl.cli sim`` into ``out``; ``limit_bytes``: a full disk (RLIMIT_FSIZE)."""
    cfg = tmp_path / f"{out.name}.toml"
    cfg.write_text(config)

    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write beyond fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return subprocess.run(
        [sys.executable, "-m", "robotctl.cli", "sim", "--config", str(cfg), "--episodes",
         str(episodes), "--seed", "1", "--out", str(out), *extra],
        capture_output=True, text=True, cwd=tmp_path, timeout=300,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        preexec_fn=limit if limit_bytes is not None else None,
    )


def one_error_line(p: subprocess.CompletedProcess) -> str:
    """The one error line of a failed run, checked to be the only thing after the progress."""
    assert p.returncode == 1, p.stderr
    assert "Traceback" not in p.stderr, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip() and "[" not in ln[:12]]
    assert len(lines) == 1 and lines[0].startswith("robotctl sim: error: "), p.stderr
    return lines[0]


def counts(db: Path) -> tuple[int, int]:
    with sqlite3.connect(db) as conn:
        return (conn.execute("SELECT count(*) FROM episodes").fetchone()[0],
                conn.execute("SELECT count(*) FROM experiences").fetchone()[0])


# -- 1. a resume never cuts the store to match a missing checkpoint ------------------------------

def test_resume_without_checkpoints_refuses_and_keeps_every_episode(tmp_path):
    out = tmp_path / "run"
    assert cli(tmp_path, out).returncode == 0
    before = counts(out / "run.db")
    assert before[0] == 3 and before[1] > 0
    for name in ("checkpoint.npz", "checkpoint.prev.npz"):
        (out / name).unlink()
    line = one_error_line(cli(tmp_path, out, "--resume"))
    assert f"run.db holds 3 episodes and {before[1]} experiences but no checkpoint" in line
    assert "--force" in line and "nothing was changed" in line
    assert counts(out / "run.db") == before
    # the daemon's path: build(resume=True), as robotctl/daemon/service.py calls it
    config = load_config(tmp_path / "run.toml")
    with pytest.raises(CheckpointError, match="no checkpoint"):
        build(dataclasses.replace(config, run=dataclasses.replace(config.run, episodes=3, seed=1)),
              out=out, resume=True)
    assert counts(out / "run.db") == before


def test_resume_from_a_checkpoint_older_than_its_period_refuses(tmp_path):
    out = tmp_path / "run"
    assert cli(tmp_path, out, episodes=4).returncode == 0
    before = counts(out / "run.db")
    # a restored backup: checkpoint.npz gone, checkpoint.prev.npz (3 episodes) is the newest,
    # and checkpoint_every = 1 cannot explain more than one unlearned episode ... so drop two
    (out / "checkpoint.npz").unlink()
    with sqlite3.connect(out / "run.db") as conn:
        conn.execute("INSERT INTO episodes SELECT idx + 4, data FROM episodes WHERE idx = 0")
    line = one_error_line(cli(tmp_path, out, "--resume", episodes=4))
    assert "run.db holds 5 episodes" in line and "has learned only 3" in line
    assert counts(out / "run.db") == (before[0] + 1, before[1])


# -- 2. --force validates everything before it deletes ---------------------------------------------

@pytest.mark.parametrize("bad, match", [
    ('driver = "nosuch://robot"', "nosuch"),
    ('camera = "opencv:0"', "classifier"),
    ('classifier = "missing.lut"', "missing.lut"),
])
def test_force_with_a_bad_config_keeps_the_good_run(tmp_path, bad, match):
    out = tmp_path / "run"
    assert cli(tmp_path, out).returncode == 0
    summary, db = (out / "summary.json").read_bytes(), counts(out / "run.db")
    config = CONFIG.replace("[run]\n", f"[run]\n{bad}\n")
    line = one_error_line(cli(tmp_path, out, "--force", config=config))
    assert match in line
    assert (out / "summary.json").read_bytes() == summary and counts(out / "run.db") == db
    assert (out / "checkpoint.npz").is_file() and (out / "learning_curve.png").is_file()


# -- 3. a failed start leaves no run behind ----------------------------------------------------

def test_a_failed_start_leaves_no_run_and_the_corrected_rerun_goes_ahead(tmp_path):
    out = tmp_path / "run"
    config = CONFIG.replace("[run]\n", '[run]\nclassifier = "missing.lut"\n')
    one_error_line(cli(tmp_path, out, config=config))
    assert not (out / "run.db").exists()
    assert cli(tmp_path, out).returncode == 0
    assert counts(out / "run.db")[0] == 3


def test_an_empty_run_db_is_not_a_run(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    RunStore.create(out / "run.db", config={}, seed=0, versions={}).close()  # died at step 0
    assert cli(tmp_path, out).returncode == 0
    assert counts(out / "run.db")[0] == 3


# -- 4. symlinks planted in the run directory ----------------------------------------------------

@pytest.fixture
def victim(tmp_path) -> Path:
    path = tmp_path / "victim.txt"
    path.write_text("precious\n")
    return path


def test_a_symlinked_lock_is_refused_and_its_target_untouched(tmp_path, victim):
    out = tmp_path / "run"
    out.mkdir()
    (out / ".lock").symlink_to(victim)
    line = one_error_line(cli(tmp_path, out))
    assert ".lock is a symbolic link" in line
    assert victim.read_text() == "precious\n" and not (out / "run.db").exists()


@pytest.mark.parametrize("name", ["run.db", "run.db-wal", "run.db-shm"])
def test_a_symlinked_store_file_is_refused(tmp_path, victim, name):
    out = tmp_path / "run"
    assert cli(tmp_path, out).returncode == 0
    (out / name).unlink(missing_ok=True)
    (out / name).symlink_to(victim)
    line = one_error_line(cli(tmp_path, out, "--resume", episodes=4))
    assert f"{name} is a symbolic link" in line
    assert victim.read_text() == "precious\n"


def test_planted_symlinks_to_a_plot_and_the_timing_are_replaced_not_followed(tmp_path, victim):
    out = tmp_path / "run"
    out.mkdir()
    names = ("learning_curve.png", "timing.json")  # not run markers: no --force needed
    for name in names:
        (out / name).symlink_to(victim)
    assert cli(tmp_path, out).returncode == 0
    assert victim.read_text() == "precious\n"
    for name in names:
        assert not (out / name).is_symlink() and (out / name).stat().st_size > 0
    assert (out / "learning_curve.png").read_bytes()[:4] == b"\x89PNG"


def test_keep_previous_links_a_planted_symlink_itself_never_its_target(tmp_path, victim):
    (tmp_path / "checkpoint.npz").symlink_to(victim)
    keep_previous(tmp_path)
    assert (tmp_path / "checkpoint.prev.npz").is_symlink()
    assert victim.stat().st_nlink == 1  # no hard link to the target inside the run directory


# -- 7. a full disk is one line, no writer-thread traceback first --------------------------------

def test_a_full_disk_is_one_line_without_the_writer_threads_traceback(tmp_path):
    p = cli(tmp_path, tmp_path / "full", episodes=30, limit_bytes=60_000)
    line = one_error_line(p)
    assert "run.db" in line or "No space" in line or "too large" in line



def test_the_daemon_refuses_to_resume_a_run_without_checkpoints_and_keeps_it(tmp_path):
    state, runtime = tmp_path / "state", tmp_path / "runtime"
    runtime.mkdir(mode=0o750)
    config = CONFIG.replace("[run]\n", '[run]\nclock = "realtime"\n') + "[loop]\n" \
        "action_time_s = 0.01\n"
    out = state / "run"
    state.mkdir()
    assert cli(tmp_path, out, config=config).returncode == 0
    before = counts(out / "run.db")
    for name in ("checkpoint.npz", "checkpoint.prev.npz"):
        (out / name).unlink()
    cfg = tmp_path / "robotctl.toml"
    cfg.write_text(config.replace("[run]\n", "[run]\nepisodes = 3\nseed = 1\n"))
    env = {k: v for k, v in os.environ.items() if k not in ("NOTIFY_SOCKET", "WATCHDOG_USEC")}
    p = subprocess.run([sys.executable, "-m", "robotctl.cli", "run", "--config", str(cfg)],
                       capture_output=True, text=True, cwd=tmp_path, timeout=120,
                       env={**env, "PYTHONPATH": str(REPO), "STATE_DIRECTORY": str(state),
                            "RUNTIME_DIRECTORY": str(runtime)})
    assert p.returncode != 0 and "Traceback" not in p.stderr, p.stderr
    errors = [ln for ln in p.stderr.splitlines() if "error" in ln.lower()]
    assert len(errors) == 1 and f"run.db holds 3 episodes and {before[1]} experiences but no " \
        "checkpoint" in errors[0], p.stderr
    assert counts(out / "run.db") == before
