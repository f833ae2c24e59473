"""Soak: the daemon (``robotctl run``) on the simulator in real time for N minutes.

Starts ``robotctl run`` on the example config (``systemd/robotctl.toml``, the simulator as
shipped) in a scratch state directory, with shorter actions so that many steps pass, and
samples every ``--every`` seconds: resident memory (VmRSS), the loop latency p99 over the last
1000 steps (the control socket's ``status``), and the size of ``run.db`` with its WAL. Prints
the figures at the start (after the first minute), the end and their ratio, and writes them as
JSON and a PNG. The peer: the same daemon's own first-minute figures.

    python -m bench.soak --minutes 30 [--action-time-s 0.05] [--out runs/soak]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from robotctl.daemon.control import request
from robotctl.errors import ControlError
from robotctl.plots import soak_curves

REPO = Path(__file__).resolve().parents[1]


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError(f"no VmRSS for pid {pid}")


def store_mb(run_dir: Path) -> float:
    return sum((run_dir / n).stat().st_size for n in ("run.db", "run.db-wal")
               if (run_dir / n).exists()) / 1e6


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--minutes", type=float, default=30.0)
    p.add_argument("--every", type=float, default=10.0, help="seconds between samples")
    p.add_argument("--action-time-s", type=float, default=0.05)
    p.add_argument("--config", type=Path, default=REPO / "systemd" / "robotctl.toml")
    p.add_argument("--out", type=Path, default=Path("runs/soak"))
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    root = Path(tempfile.mkdtemp(prefix="robotctl-soak-"))
    (root / "state").mkdir()
    (root / "runtime").mkdir()
    config = root / "robotctl.toml"
    text = args.config.read_text().replace(
        "action_time_s = 0.5", f"action_time_s = {args.action_time_s}")
    config.write_text(text)
    env = {**os.environ, "STATE_DIRECTORY": str(root / "state"),
           "RUNTIME_DIRECTORY": str(root / "runtime"), "PYTHONPATH": str(REPO)}
    socket = root / "runtime" / "robotctl.sock"
    with (root / "daemon.log").open("wb") as log:
        proc = subprocess.Popen([sys.executable, "-m", "robotctl.cli", "run", "--config",
                                 str(config)], stderr=log, stdout=log, env=env, cwd=root)
    samples: list[dict] = []
    t0 = time.monotonic()
    try:
        while (elapsed := time.monotonic() - t0) < 60 * args.minutes:
            time.sleep(args.every)
            if proc.poll() is not None:
                sys.exit(f"the daemon exited {proc.returncode}; see {root / 'daemon.log'}")
            try:
                status = request(socket, "status")
            except ControlError:
                continue  # not serving yet
            samples.append({
                "t_min": round((time.monotonic() - t0) / 60, 3),
                "rss_mb": round(rss_mb(proc.pid), 2),
                "loop_p99_ms": status.get("loop_p99_ms"),
                "store_mb": round(store_mb(root / "state" / "run"), 3),
                "steps": status["learner"]["offered"] if "learner" in status else 0,
                "episode": status.get("episode"),
            })
            s = samples[-1]
            print(f"{elapsed / 60:6.1f} min: rss {s['rss_mb']:.1f} MB, loop p99 "
                  f"{s['loop_p99_ms']} ms, store {s['store_mb']:.2f} MB, steps {s['steps']}",
                  flush=True)
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(30)
    first = next(s for s in samples if s["t_min"] >= 1.0)
    last = samples[-1]
    result = {"minutes": args.minutes, "action_time_s": args.action_time_s,
              "exit_code": proc.returncode, "after_1_min": first, "end": last,
              "rss_growth": round(last["rss_mb"] / first["rss_mb"] - 1, 4), "samples": samples}
    (args.out / "soak.json").write_text(json.dumps(result, indent=1) + "\n")
    soak_curves(samples, args.out / "soak.png")
    print(f"\n{'':14}{'after 1 min':>14}{'end':>14}")
    for key, label in (("rss_mb", "RSS, MB"), ("loop_p99_ms", "loop p99, ms"),
                       ("store_mb", "store, MB"), ("steps", "steps")):
        print(f"{label:<14}{first[key]!s:>14}{last[key]!s:>14}")
    print(f"resident memory grew {100 * result['rss_growth']:+.1f}% after the first minute; "
          f"daemon exit code {proc.returncode}; {args.out / 'soak.png'}")


if __name__ == "__main__":
    main()
