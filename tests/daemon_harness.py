"""A ``robotctl run`` daemon in a subprocess, with its own NOTIFY_SOCKET, state and runtime
directories, for the daemon tests."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from robotctl.daemon.control import request

REPO = Path(__file__).resolve().parents[1]


# a realtime daemon on the simulator that runs until stopped: 20 ms actions, 15-step episodes
FAST = """
[run]
episodes = 100000
clock = "realtime"
[loop]
action_time_s = 0.02
[centre]
steps_per_episode = 15
"""

class Daemon:
    """``robotctl run --config CONFIG [ARGS]`` under ``root``; notifications collected in
    ``notes``.

    With ``systemd_dirs`` (the default) it gets ``$STATE_DIRECTORY`` and ``$RUNTIME_DIRECTORY``
    as under systemd; without, neither, as a user starts it in ``root``: the run directory and
    socket are then ``root/run`` and ``root/run/robotctl.sock``. ``preexec_fn`` runs in the
    child before it starts (e.g. to lower its file descriptor limit). ``entry`` is how Python
    runs it: ``-m robotctl.cli``, or ``-c CODE`` that ends in it (to inject a fault).
    """

    def __init__(self, root: Path, config: str, *, env: dict[str, str] | None = None,
                 watchdog_usec: int = 400_000, args: tuple[str, ...] = (),
                 systemd_dirs: bool = True, preexec_fn=None,
                 entry: tuple[str, ...] = ("-m", "robotctl.cli")) -> None:
        self.root = root
        (root / "state").mkdir(parents=True, exist_ok=True)
        (root / "runtime").mkdir(mode=0o750, parents=True, exist_ok=True)
        self.config = root / "robotctl.toml"
        self.config.write_text(config)
        self.socket = root / ("runtime" if systemd_dirs else "run") / "robotctl.sock"
        self.run_dir = root / ("state" if systemd_dirs else "") / "run"
        self.notes: list[tuple[float, str]] = []
        self._notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        notify_path = root / "notify"
        notify_path.unlink(missing_ok=True)
        self._notify.bind(str(notify_path))
        self._notify.settimeout(0.2)
        self._reading = True
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self.log = root / f"daemon-{time.monotonic_ns()}.log"
        environ = {**(env or os.environ), "PYTHONPATH": str(REPO),
                   "STATE_DIRECTORY": str(root / "state"),
                   "RUNTIME_DIRECTORY": str(root / "runtime"),
                   "NOTIFY_SOCKET": str(notify_path), "WATCHDOG_USEC": str(watchdog_usec)}
        environ.pop("WATCHDOG_PID", None)
        if not systemd_dirs:
            del environ["STATE_DIRECTORY"], environ["RUNTIME_DIRECTORY"]
        with self.log.open("wb") as err:
            self.proc = subprocess.Popen(
                [sys.executable, *entry, "run", "--config", str(self.config),
                 *args],
                stdout=subprocess.DEVNULL, stderr=err, cwd=root, env=environ,
                preexec_fn=preexec_fn)

    def _read(self) -> None:
        while self._reading:
            try:
                data = self._notify.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            now = time.monotonic()
            self.notes.extend((now, line) for line in data.decode().splitlines())

    def episodes(self) -> list[dict]:
        """The finished episodes in the run directory's summary.json (none yet: [])."""
        try:
            return json.loads((self.run_dir / "summary.json").read_text())["episodes"]
        except (OSError, ValueError):
            return []

    def stderr(self) -> str:
        return self.log.read_text()

    def wait_for(self, what: str, predicate, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if self.proc.poll() is not None:
                raise AssertionError(f"daemon exited {self.proc.returncode} waiting for {what}:"
                                     f"\n{self.stderr()}")
            if time.monotonic() > deadline:
                raise AssertionError(f"no {what} within {timeout_s} s:\n{self.stderr()}")
            time.sleep(0.02)

    def wait_ready(self, timeout_s: float = 60.0) -> None:
        self.wait_for("READY=1", lambda: any(n == "READY=1" for _, n in self.notes), timeout_s)

    def ctl(self, command: str) -> dict:
        return request(self.socket, command)

    def status(self) -> dict:
        return self.ctl("status")

    def terminate(self, sig: int = signal.SIGTERM, timeout_s: float = 30.0) -> float:
        """Send ``sig``; return the seconds until the process exited."""
        t0 = time.monotonic()
        self.proc.send_signal(sig)
        self.proc.wait(timeout_s)
        return time.monotonic() - t0

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
        self._reading = False
        self._notify.close()
        self._reader.join(2)

    def __enter__(self) -> Daemon:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
