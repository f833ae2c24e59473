"""Latency of the Thymio links: through medulla on D-Bus, and over the robot's own wire.

Starts a private stack (dbus-daemon, headless asebaplayground, asebamedulla; tests/aseba_stack.py)
and prints median and p99 of robotctl's ``ThymioDBusDriver.set_wheels()`` and ``read()`` next to
the raw ``SetVariable`` / ``SendEventName`` / ``GetVariable`` calls made from an independent
dbus-next connection (the peer: what a user scripting medulla by hand would call), interleaved
call by call, then the stop latency of the on-robot dead-man timer after a controller process is
SIGKILLed. Needs Debian's aseba, dbus and an en_US.UTF-8 locale (it says what to install).

Then the direct links (``thymio+tcp`` straight to a second playground's port, ``thymio+serial``
through a real pty bridged to it: tests/aseba_tap.py): the same two calls, and the driver's own
CPU per call against an instant responder (tests/aseba_fake.py's fake node in another process
over a socketpair, answering at once), which separates the protocol's cost from the playground's
30 ms simulation step. CPU is ``time.process_time()`` of this process: the caller, the link's
reader thread and the driver's watcher together.

Examples (from the repository root)::

    .venv/bin/python -m bench.link --quick    # 200 writes, 30 reads, 2 stop trials: ~40 s
    .venv/bin/python -m bench.link            # the documented run: 500 writes, 100 reads, 5 trials
    .venv/bin/python -m bench.link --direct   # the direct links only

Figures are whole-machine wall times: noisy, for sizing, not for thresholds.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import selectors
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from bench.machine import deb_version, describe, load
from drivers import open_driver
from drivers.thymio_dbus import SENSORS_VARIABLE, WHEELS_EVENT
from drivers.thymio_direct import ThymioDirectDriver
from tests.aseba_fake import FakeNode, SocketTransport
from tests.aseba_stack import INSTALL, NODE, AsebaStack, missing_components
from tests.aseba_tap import Playground, Tap

REPO = Path(__file__).resolve().parents[1]
WATCHDOG_MS = 500
CHILD_PERIOD_S = 0.1  # shorter than the keep-alive period, so every send is a printed command
CHILD = """
import sys, time
from bench.machine import deb_version, describe, load
from drivers import open_driver
drv = open_driver(sys.argv[1])
while True:
    drv.set_wheels(0.4, -0.4)
    print(time.monotonic(), flush=True)
    time.sleep(float(sys.argv[2]))
"""


def timed(fns: list[Callable[[], object]], n: int) -> list[list[float]]:
    """Wall time, ms, of ``n`` calls of each of ``fns``, interleaved so that all of them meet
    the same phase of the playground's simulation step."""
    out: list[list[float]] = [[] for _ in fns]
    for _ in range(n):
        for fn, times in zip(fns, out, strict=True):
            began = time.perf_counter()
            fn()
            times.append((time.perf_counter() - began) * 1000)
    return out


def line(label: str, ms: list[float]) -> str:
    """Median and p99; the share under 5 ms shows the playground's two modes (a GetVariable
    usually waits for its next simulation step, ~30 ms, but in some stretches returns at once)."""
    p99 = statistics.quantiles(ms, n=100)[98] if len(ms) >= 2 else ms[0]
    fast = sum(t < 5 for t in ms) / len(ms)
    return (f"{label:<36} median {statistics.median(ms):7.2f} ms  p99 {p99:7.2f} ms  "
            f"({len(ms)} calls, {fast:4.0%} under 5 ms)")


@contextlib.contextmanager
def killed_driver(url: str, env: dict[str, str]) -> Iterator[tuple[float, Callable[[], float]]]:
    """A controller driving through ``url``, SIGKILLed a second after it started driving:
    yields the monotonic time of the kill and a function that reads its last command's time."""
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, url, str(CHILD_PERIOD_S)],
        stdout=subprocess.PIPE, env={**env, "PYTHONPATH": str(REPO)}, text=True,
    )
    try:
        with selectors.DefaultSelector() as sel:
            sel.register(child.stdout, selectors.EVENT_READ)
            if not sel.select(15):
                raise TimeoutError("the controller process never started driving")
        time.sleep(1.0)
        child.send_signal(signal.SIGKILL)
        killed = time.monotonic()
        child.wait(5)
        yield killed, lambda: float(child.stdout.read().split()[-1])
    finally:
        child.kill()
        child.wait(5)
        child.stdout.close()


def stop_trial(stack: AsebaStack) -> tuple[float, float]:
    """SIGKILL a driving controller; (ms from the kill, ms from its last command) to the stop."""
    with killed_driver(stack.url(watchdog_ms=WATCHDOG_MS), stack.env) as (killed, last):
        last_command = last()
        while stack.peer.get("motor.left.target") != [0]:
            if time.monotonic() - killed > 5:
                raise TimeoutError("the robot never stopped")
        stopped = time.monotonic()
        return (stopped - killed) * 1000, (stopped - last_command) * 1000


def measure(url: str, writes: int, reads: int) -> tuple[list[float], list[float]]:
    """Wall times, ms, of ``writes`` set_wheels() then ``reads`` read() through ``url``."""
    with open_driver(url) as drv:
        commands = iter([(0.3, -0.3), (-0.3, 0.3)] * writes)
        w = timed([lambda: drv.set_wheels(*next(commands))], writes)[0]
        drv.stop()
        r = timed([drv.read], reads)[0]
    return w, r


def direct_links(root: Path, writes: int, reads: int, trials: int) -> None:
    """thymio+tcp straight to a playground and thymio+serial through a pty bridge."""
    pg = Playground(root)
    try:
        pg.wait_no_client()
        tcp = measure(pg.url(), writes, reads)
        tap = Tap(pg, mode="pty")
        try:
            pty = measure(tap.url(), writes, reads)
        finally:
            tap.close()
        for label, (w, r) in (("thymio+tcp (playground)", tcp),
                              ("thymio+serial (pty bridge)", pty)):
            print(line(f"{label} set_wheels()", w))
            print(line(f"{label} read()", r))
        tap = Tap(pg, mode="pty")
        try:
            ms = [direct_stop_trial(tap) for _ in range(trials)]
        finally:
            tap.close()
        print(f"thymio+serial stop (watchdog {WATCHDOG_MS} ms) after the SIGKILL median "
              f"{statistics.median(ms):5.0f} ms  min {min(ms):5.0f}  max {max(ms):5.0f} "
              f"({len(ms)} trials)")
    finally:
        pg.close()


def direct_stop_trial(tap: Tap) -> float:
    """SIGKILL a driving controller on the pty; ms from the kill to the targets at zero, as
    the tap reads them."""
    with killed_driver(tap.url(watchdog_ms=WATCHDOG_MS), dict(os.environ)) as (killed, _):
        while tap.motors() != (0.0, 0.0):
            if time.monotonic() - killed > 5:
                raise TimeoutError("the robot never stopped")
        return (time.monotonic() - killed) * 1000


def instant_responder(n: int) -> None:
    """The driver's own CPU and wall time per call against a node that answers at once."""
    ours, theirs = socket.socketpair()
    pid = os.fork()
    if pid == 0:  # the fake node: its CPU is not ours
        ours.close()
        node = FakeNode(sock=theirs)
        node.record = False
        node.wait()
        os._exit(0)
    theirs.close()
    try:
        drv = ThymioDirectDriver("thymio+tcp://instant", SocketTransport(ours, "instant"))
        try:
            for what, call in (("read()", drv.read),
                               ("set_wheels()", lambda: drv.set_wheels(0.3, -0.3))):
                for _ in range(50):
                    call()  # warm up
                wall, cpu0 = [], time.process_time()
                for _ in range(n):
                    began = time.perf_counter()
                    call()
                    wall.append((time.perf_counter() - began) * 1000)
                cpu_ms = (time.process_time() - cpu0) / n * 1000
                p99 = statistics.quantiles(wall, n=100)[98]
                print(f"instant responder {what:<13} CPU {cpu_ms:6.3f} ms per call   wall "
                      f"median {statistics.median(wall):6.3f} ms  p99 {p99:6.3f} ms  ({n} calls)")
            drv.stop()
        finally:
            drv.close()
    finally:
        os.waitpid(pid, 0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--writes", type=int, default=500, help="set_wheels calls (500)")
    parser.add_argument("--reads", type=int, default=100, help="read calls (100)")
    parser.add_argument("--trials", type=int, default=5, help="SIGKILL stop trials (5)")
    parser.add_argument("--quick", action="store_true", help="200 writes, 30 reads, 2 trials")
    parser.add_argument("--direct", action="store_true",
                        help="only the direct links (thymio+tcp, thymio+serial), no medulla")
    parser.add_argument("--instant", type=int, default=5000,
                        help="calls against the instant responder (5000)")
    args = parser.parse_args(argv)
    if args.quick:
        args.writes, args.reads, args.trials, args.instant = 200, 30, 2, 2000
    print(describe(f"aseba {deb_version('aseba')}"))
    missing = missing_components()
    if missing:
        print(f"missing {', '.join(missing)}; install with: {INSTALL}", file=sys.stderr)
        return 1
    if not args.direct:
        medulla(args)
    print(f"direct links ({args.writes} writes and {args.reads} reads each):")
    with tempfile.TemporaryDirectory(prefix="thymio-direct-") as root:
        direct_links(Path(root), args.writes, args.reads, args.trials)
    instant_responder(args.instant)
    print(f"after the run: {load()}")
    return 0


def medulla(args: argparse.Namespace) -> None:
    """The D-Bus link through medulla, beside raw D-Bus calls, and the dead-man's stop."""
    with tempfile.TemporaryDirectory(prefix="thymio-bench-") as root:
        stack = AsebaStack(Path(root))
        try:
            stack.start()
            peer = stack.peer
            with open_driver(stack.url(watchdog_ms=WATCHDOG_MS)) as drv:
                commands = iter([(0.3, -0.3), (-0.3, 0.3)] * args.writes)
                writes = timed([
                    lambda: drv.set_wheels(*next(commands)),
                    lambda: peer.call("SendEventName", "san", (WHEELS_EVENT, [0, 0])),
                    lambda: peer.set("motor.left.target", [0]),
                ], args.writes)
                drv.stop()
                reads = timed([
                    drv.read,
                    lambda: peer.get(SENSORS_VARIABLE),
                    lambda: peer.get("prox.horizontal", NODE),
                ], args.reads)
            print(f"({args.writes} writes and {args.reads} reads each, interleaved; "
                  "robotctl's call first, the peer's indented below it)")
            print(line("ThymioDBusDriver.set_wheels()", writes[0]))
            print(line("  peer SendEventName", writes[1]))
            print(line("  peer SetVariable motor.left.target", writes[2]))
            print(line("ThymioDBusDriver.read()", reads[0]))
            print(line(f"  peer GetVariable {SENSORS_VARIABLE}", reads[1]))
            print(line("  peer GetVariable prox.horizontal", reads[2]))
            trials = [stop_trial(stack) for _ in range(args.trials)]
            for i, since in enumerate(("the SIGKILL", "the last command")):
                ms = [t[i] for t in trials]
                print(f"stop (watchdog {WATCHDOG_MS} ms) after {since:<17} median "
                      f"{statistics.median(ms):5.0f} ms  min {min(ms):5.0f}  max {max(ms):5.0f} "
                      f"({len(ms)} trials)")
        finally:
            stack.close()


if __name__ == "__main__":
    sys.exit(main())
