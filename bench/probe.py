"""A probe of bad inputs and faults over every robotctl subcommand and every config key.

Each case (``bench/probe_cases.py``) runs robotctl once with one nonsense input: a negative, zero,
NaN, infinite, 1e300 or beyond-64-bit number, a value of the wrong type, an unknown key or table,
a missing file, a folder, an empty or junk file, a dangling or looping symlink instead of a file,
an output path under a file, a fake control socket that answers junk, endlessly, deeply nested
JSON or never, a planted symlink in a run directory, a run whose checkpoints are gone. It runs
in a fresh folder of its own, in its own process group, stdin from /dev/null, with a memory
limit (RLIMIT_AS, ``--memory-gib``) so that a giant allocation fails fast, and is killed at
``--timeout``. Its outcome is *clean* when it:

- exits non-zero within the time limit (killed at the limit: ``hang``; exit 0: ``accepted``);
- prints exactly one stderr line, ``robotctl CMD: ...error...``, after argparse's usage block if
  any (else ``lines``), that names the key, option or file (else ``unnamed``);
- prints no traceback (``traceback``) and dies of no signal (``signal``);
- leaves no file or folder behind in its folder (``wrote``), and changes nothing it must keep
  (a planted symlink's target, the rows of a run's store: ``lost``).

Each command's valid base invocation runs too, as a control that must exit 0 (else its
variants' refusals prove nothing). Processes: by default each case is a fork of this process,
which has imported robotctl once (a fresh interpreter costs ~0.7 s of CPU per case, too much
for ~1000 cases in 5 minutes on 2 cores); ``--spawn`` starts ``python -m robotctl.cli`` for each
(``subprocess``, the limit set in ``preexec_fn``): slower, and the judge when the two disagree.

Example::

    python -m bench.probe --json probe.json               # every case; prints counts, failures
    python -m bench.probe --only 'sim,config [loop]' -v   # some groups, each case's outcome
    python -m bench.probe --list                          # the cases, not run
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import importlib
import json
import logging
import os
import resource
import signal
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PRELOAD = ("robotctl.cli", "robotctl.plots", "robotctl.runs.build", "robotctl.runs.run",
           "robotctl.experiments", "robotctl.daemon.service", "matplotlib.pyplot")
PEER = r"""
import os, socket, sys, time
path, mode = sys.argv[1], sys.argv[2]
s = socket.socket(socket.AF_UNIX)
s.bind(path)
s.listen(8)
while True:
    c, _ = s.accept()
    c.settimeout(5)
    try:
        c.recv(65536)
        if mode == "junk":
            c.sendall(b"\x00\xff this is not json\n")
        elif mode == "deep":
            c.sendall(b"[" * 200000 + b"\n")
        elif mode == "endless":
            while True:
                c.sendall(b"x" * 65536)
        else:
            time.sleep(3600)
    except OSError:
        pass
    c.close()
"""


@dataclass
class Outcome:
    """What a case did: exit status (negative: signal), seconds, stderr, failure reasons."""
    rc: int | None
    seconds: float
    stderr: str
    reasons: list[str]


def _limit(memory_bytes: int) -> None:
    resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, memory_bytes))


def _child(argv: list[str], work: Path, out: Path, err: Path, memory_bytes: int) -> None:
    """In the fork: become robotctl with ``argv`` in ``work``; never returns."""
    code = 1
    atexit._clear()  # the probe's own exit functions (its temporary folder) are not the case's
    try:
        os.setpgid(0, 0)
        os.chdir(work)
        for fd, path, flags in ((0, os.devnull, os.O_RDONLY),
                                (1, out, os.O_WRONLY | os.O_CREAT | os.O_TRUNC),
                                (2, err, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)):
            new = os.open(path, flags, 0o644)
            os.dup2(new, fd)
            os.close(new)
        # the interpreter's own streams and logging, whatever the probe's caller had put there
        sys.stdin = open(0, closefd=False)  # noqa: SIM115
        sys.stdout = open(1, "w", buffering=1, closefd=False)  # noqa: SIM115
        sys.stderr = open(2, "w", buffering=1, closefd=False)  # noqa: SIM115
        logging.root.handlers.clear()
        _limit(memory_bytes)
        from robotctl import cli

        try:
            code = cli.main(argv)
        except SystemExit as e:  # argparse; what the interpreter would print and return
            if isinstance(e.code, str):
                print(e.code, file=sys.stderr)
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        except BaseException:
            traceback.print_exc()
            code = 1
        for t in threading.enumerate():  # the interpreter waits for non-daemon threads
            if t is not threading.main_thread() and not t.daemon:
                t.join()
        atexit._run_exitfuncs()
        sys.stdout.flush()
        sys.stderr.flush()
    except BaseException:
        with contextlib.suppress(BaseException):
            traceback.print_exc()
    os._exit(code if isinstance(code, int) else 1)


class Forked:
    """A case in a fork of this process: ``poll()``, ``kill()``, like a Popen."""

    def __init__(self, argv: list[str], work: Path, out: Path, err: Path, memory: int) -> None:
        sys.stdout.flush()
        sys.stderr.flush()
        self.pid = os.fork()
        if self.pid == 0:
            _child(argv, work, out, err, memory)
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def kill(self) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.pid, signal.SIGKILL)


def _spawn(argv: list[str], work: Path, out: Path, err: Path, memory: int) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    with out.open("wb") as o, err.open("wb") as e:
        return subprocess.Popen([sys.executable, "-m", "robotctl.cli", *argv], cwd=work,
                                stdin=subprocess.DEVNULL, stdout=o, stderr=e, env=env,
                                start_new_session=True, preexec_fn=lambda: _limit(memory))


def _tree(root: Path) -> dict[str, tuple]:
    """Every path under ``root`` (not following symlinks) -> (kind, size, mtime)."""
    out = {}
    for dirpath, dirs, files in os.walk(root):
        for name in dirs + files:
            p = Path(dirpath) / name
            st = p.lstat()
            out[str(p.relative_to(root))] = (st.st_mode >> 12, st.st_size, st.st_mtime_ns)
    return out


def _rows(db: Path) -> dict[str, object]:
    """A run store's episode and experience rows, as text; {} if unreadable."""
    if not db.exists():
        return {}
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return {"episodes": [repr(r) for r in con.execute("SELECT * FROM episodes ORDER BY 1")],
                "experiences": [repr(r) for r in con.execute(
                    "SELECT * FROM experiences ORDER BY episode, step")]}
    except sqlite3.Error:
        return {}
    finally:
        con.close()


def _watermark(db: Path) -> None:
    """Mark the first experience (its time + 1000 s): a simulated run is deterministic, so a
    store destroyed and run again would hold the same rows; it cannot hold the mark."""
    con = sqlite3.connect(db)
    try:
        with con:
            con.execute("UPDATE experiences SET time_s = time_s + 1000.0 "
                        "WHERE episode = 0 AND step = 0")
    finally:
        con.close()


def _store_loss(before: dict, after: dict) -> str:
    """How the store lost what it held: rows gone or rewritten (a re-run is not the record)."""
    losses = []
    for table in ("episodes", "experiences"):
        old, new = before.get(table, []), set(after.get(table, []))
        gone = sum(row not in new for row in old)
        if gone:
            losses.append(f"{gone} of {len(old)} {table} gone or rewritten")
    return ", ".join(losses)


def _kept(key: str, work: Path) -> object:
    """What must not change: a file's bytes, or (``db:PATH``) a run store's row counts."""
    if key.startswith("db:"):
        return _rows(work / key[3:])
    p = work / key
    return p.read_bytes() if p.exists() else None


def _cpu_seconds(pid: int) -> float | None:
    """CPU seconds (user + system) process ``pid`` has used so far; None if unknown."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _error_line(stderr: str) -> tuple[list[str], bool]:
    """stderr's lines without argparse's usage block; whether there was one."""
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    usage = bool(lines) and lines[0].startswith("usage:")
    if usage:
        i = 1
        while i < len(lines) and lines[i].startswith(" "):
            i += 1
        lines = lines[i:]
    return lines, usage


def judge(case, rc: int | None, seconds: float, stderr: str, written: list[str],
          lost: list[str], cpu: float | None = None) -> list[str]:
    """Why the outcome is not clean (empty: clean); ``cpu``: a hang's CPU seconds."""
    reasons = []
    if rc is None:
        busy = "" if cpu is None else f", {cpu:.1f} s of CPU"
        return [f"hang (killed after {seconds:.0f} s{busy})"]
    if "Traceback (most recent call last)" in stderr:
        reasons.append("traceback")
    if rc < 0:
        reasons.append(f"signal {-rc}")
    if lost:
        reasons.append("lost " + ", ".join(lost))
    if case.control:
        if rc != 0:
            reasons.append(f"base failed (exit {rc})")
        return reasons
    if rc == 0 and not case.keeps:
        reasons.append("accepted (exit 0)")
        return reasons
    if rc == 0:
        return reasons  # went on without harm: the kept files are what counts
    lines, _ = _error_line(stderr)
    if len(lines) != 1:
        reasons.append(f"lines ({len(lines)} stderr lines)")
    if lines and not lines[-1].startswith(f"robotctl {case.argv[0]}"):
        reasons.append("not 'robotctl CMD:'")
    text = "\n".join(lines).lower()
    if not any(n.lower() in text for n in case.names if n):
        reasons.append("unnamed")
    if written:
        reasons.append("wrote " + ", ".join(sorted(written)[:4]))
    return reasons


class Probe:
    """Runs cases ``jobs`` at a time in ``root``; each case in ``root/NNNN``."""

    def __init__(self, root: Path, *, jobs: int, timeout_s: float, memory_gib: float,
                 spawn: bool) -> None:
        self.root, self.jobs, self.timeout_s, self.spawn = root, jobs, timeout_s, spawn
        self.memory = int(memory_gib * 2**30)
        self.shared = root / "shared"
        self.counter = 0

    def _start(self, case):
        from bench.probe_cases import write_files

        self.counter += 1
        home = self.root / f"{self.counter:04d}"
        work = home / "work"
        work.mkdir(parents=True)
        write_files(case, work, self.shared)
        peer = None
        if case.peer:
            peer = subprocess.Popen([sys.executable, "-c", PEER, "peer.sock", case.peer],
                                    cwd=work, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.DEVNULL)
            deadline = time.monotonic() + 10
            while not (work / "peer.sock").exists() and time.monotonic() < deadline:
                time.sleep(0.01)
        for k in case.keeps:
            if k.startswith("db:"):
                _watermark(work / k[3:])
        kept = {k: _kept(k, work) for k in case.keeps}  # first: reading a store may add -shm
        before = _tree(work)
        run = _spawn if self.spawn else Forked
        proc = run(case.argv, work, home / "stdout", home / "stderr", self.memory)
        return {"case": case, "home": home, "proc": proc, "t0": time.monotonic(),
                "before": before, "kept": kept, "peer": peer}

    def _finish(self, job: dict, rc: int | None, cpu: float | None = None) -> Outcome:
        case, home = job["case"], job["home"]
        seconds = time.monotonic() - job["t0"]
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(job["proc"].pid, signal.SIGKILL)  # what the case left running
        if job["peer"] is not None:
            job["peer"].kill()
            job["peer"].wait()
        work = home / "work"
        after = _tree(work)
        written = [p for p in after if p not in job["before"] and p != "peer.sock"
                   and not p.startswith("__pycache__")]
        lost = []
        for k, v in job["kept"].items():
            now = _kept(k, work)
            if k.startswith("db:"):
                if why := _store_loss(v, now):
                    lost.append(f"{k[3:]}: {why}")
            elif now != v:
                lost.append(f"{k} changed")
        stderr = (home / "stderr").read_text(errors="replace")
        reasons = judge(case, rc, seconds, stderr, written, lost, cpu)
        return Outcome(rc, round(seconds, 2), stderr[-2000:], reasons)

    def run(self, cases: list, on_done) -> None:
        """Run every case; ``on_done(case, outcome)`` as each ends."""
        pending, running, again = [(c, 1.0) for c in cases], [], []
        while pending or running or again:
            if not pending and not running:  # the starved ones, once more, with twice the time
                pending, again = again, []
            while pending and len(running) < self.jobs:
                case, stretch = pending.pop(0)
                running.append({**self._start(case), "stretch": stretch})
            time.sleep(0.01)
            for job in list(running):
                rc = job["proc"].poll()
                limit = max(self.timeout_s, job["case"].timeout_s or 0) * job["stretch"]
                late = time.monotonic() - job["t0"] > limit
                if rc is None and not late:
                    continue
                cpu = None
                if rc is None:
                    cpu = _cpu_seconds(job["proc"].pid)
                    job["proc"].kill()
                    while job["proc"].poll() is None:
                        time.sleep(0.01)
                running.remove(job)
                outcome = self._finish(job, rc, cpu)
                if rc is None and job["stretch"] == 1.0 and cpu is not None and cpu < limit / 4:
                    # it barely ran: a machine shared with others starved it, or it waits; a
                    # second try tells which, so that a loaded machine does not invent hangs
                    again.append((job["case"], 2.0))
                    continue
                on_done(job["case"], outcome)

    def prepare(self) -> None:
        """The shared fixtures, once: a run, recorded data, an evaluation."""
        from bench.probe_cases import STOPPED, TINY, shared_fixtures

        self.shared.mkdir(parents=True)
        (self.shared / "c.toml").write_text(TINY)
        (self.shared / "stopped.toml").write_text(STOPPED)
        for name, argv, stop in shared_fixtures():
            home = self.root / f"shared-{name}"
            home.mkdir()
            run = _spawn if self.spawn else Forked
            proc = run(argv, self.shared, home / "stdout", home / "stderr", self.memory)
            t0, db = time.monotonic(), self.shared / name / "run.db"
            while proc.poll() is None:
                if time.monotonic() - t0 > 120:
                    proc.kill()
                if stop and len(_rows(db).get("episodes", ())) >= stop:
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(proc.pid, signal.SIGTERM)
                time.sleep(0.02)
            if proc.poll() not in ((0, 143) if stop else (0,)):
                raise SystemExit(f"probe: the shared fixture {name} failed "
                                 f"({' '.join(argv)}):\n{(home / 'stderr').read_text()}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.probe",
                                description=__doc__.split("\n\n")[0],
                                epilog=__doc__.split("Example::")[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--json", type=Path, metavar="FILE", help="write every case and outcome here")
    p.add_argument("--only", metavar="GROUPS",
                   help="comma-separated groups (a command, or 'config [table]'; 'config' for "
                        "all config tables)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, metavar="N",
                   help="cases at once (default: one per core)")
    p.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="seconds before a case counts as a hang and is killed (default 10; a "
                        "few heavy bases get more)")
    p.add_argument("--memory-gib", type=float, default=2.0, metavar="G",
                   help="address-space limit of each case, GiB (default 2)")
    p.add_argument("--spawn", action="store_true",
                   help="a fresh interpreter per case (subprocess) instead of a fork")
    p.add_argument("--keep", type=Path, metavar="DIR",
                   help="run the cases in DIR and keep their folders (default: a temporary one)")
    p.add_argument("--list", action="store_true", help="print the cases, run none")
    p.add_argument("-v", "--verbose", action="store_true", help="print every case's outcome")
    args = p.parse_args(argv)
    if args.jobs < 1 or not 0 < args.timeout <= 3600 or not 0.25 <= args.memory_gib <= 64:
        p.error("--jobs >= 1, 0 < --timeout <= 3600 and 0.25 <= --memory-gib <= 64")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: forks and BLAS threads
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from bench.probe_cases import all_cases, as_json

    for module in PRELOAD:  # once here rather than in every fork
        with contextlib.suppress(ImportError):
            importlib.import_module(module)

    cases = all_cases()
    if args.only:
        wanted = {w.strip() for w in args.only.split(",")}
        cases = [c for c in cases if c.group in wanted
                 or ("config" in wanted and c.group.startswith("config"))]
    if args.list:
        for c in cases:
            print(f"{c.group:30} {c.name:50} robotctl {' '.join(c.argv)}")
        print(f"{len(cases)} cases")
        return 0
    if args.keep:
        args.keep.mkdir(parents=True, exist_ok=False)
        root, cleanup = args.keep.resolve(), None
    else:
        cleanup = tempfile.TemporaryDirectory(prefix="robotctl-probe-")
        root = Path(cleanup.name)
    probe = Probe(root, jobs=args.jobs, timeout_s=args.timeout, memory_gib=args.memory_gib,
                  spawn=args.spawn)
    t0 = time.monotonic()
    probe.prepare()
    results: list[tuple] = []
    counts: dict[str, Counter] = defaultdict(Counter)

    def done(case, outcome: Outcome) -> None:
        results.append((case, outcome))
        counts[case.group]["clean" if not outcome.reasons else "failed"] += 1
        if args.verbose:
            verdict = "clean" if not outcome.reasons else "; ".join(outcome.reasons)
            print(f"{case.group:26} {case.name:46} {outcome.seconds:6.2f} s  {verdict}",
                  flush=True)

    try:
        probe.run(cases, done)
    finally:
        if cleanup is not None:
            cleanup.cleanup()
    wall = time.monotonic() - t0
    failed = [(c, o) for c, o in results if o.reasons]
    print(f"\n{'group':32} {'cases':>6} {'clean':>6} {'failed':>7}")
    for group in sorted(counts):
        n = counts[group]
        print(f"{group:32} {n['clean'] + n['failed']:6d} {n['clean']:6d} {n['failed']:7d}")
    print(f"{'all':32} {len(results):6d} {len(results) - len(failed):6d} {len(failed):7d}   "
          f"({wall:.0f} s, {args.jobs} at once, {'spawned' if args.spawn else 'forked'})")
    if failed:
        print("\nfailing cases:")
        for c, o in sorted(failed, key=lambda r: (r[0].group, r[0].name)):
            lines, _ = _error_line(o.stderr)
            last = lines[-1][:150] if lines else ""
            print(f"- {c.group}: {c.name}: {'; '.join(o.reasons)}"
                  + (f"\n    stderr: {last}" if last else ""))
    if args.json:
        args.json.write_text(json.dumps({
            "wall_s": round(wall, 1), "jobs": args.jobs, "spawn": args.spawn,
            "timeout_s": args.timeout, "memory_gib": args.memory_gib,
            "counts": {g: dict(n) for g, n in sorted(counts.items())},
            "cases": [{**as_json(c), "rc": o.rc, "seconds": o.seconds,
                       "clean": not o.reasons, "reasons": o.reasons,
                       "stderr_tail": o.stderr[-600:]} for c, o in results],
        }, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
