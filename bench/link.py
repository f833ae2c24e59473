"""Latency of the Thymio link through the real stack, beside the raw D-Bus calls it is built on.

Starts a private stack (dbus-daemon, headless asebaplayground, asebamedulla; tests/aseba_stack.py)
and prints median and p99 of robotctl's ``ThymioDBusDriver.set_wheels()`` and ``read()`` next to
the raw ``SetVariable`` / ``SendEventName`` / ``GetVariable`` calls made from an independent
dbus-next connection (the peer: what a user scripting medulla by hand would call), interleaved
call by call, then the stop latency of the on-robot dead-man timer after a controller process is
SIGKILLed. Needs Debian's aseba, dbus and an en_US.UTF-8 locale (it says what to install).

Examples (from the repository root)::

    .venv/bin/python -m bench.link --quick    # 200 writes, 30 reads, 2 stop trials: ~30 s
    .venv/bin/python -m bench.link            # the documented run: 500 writes, 100 reads, 5 trials

Figures are whole-machine wall times: noisy, for sizing, not for thresholds.
"""

from __future__ import annotations

import argparse
import selectors
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from bench.machine import deb_version, describe, load
from drivers import open_driver
from drivers.thymio_dbus import SENSORS_VARIABLE, WHEELS_EVENT
from tests.aseba_stack import INSTALL, NODE, AsebaStack, missing_components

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


def stop_trial(stack: AsebaStack) -> tuple[float, float]:
    """SIGKILL a driving controller; (ms from the kill, ms from its last command) to the stop."""
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, stack.url(watchdog_ms=WATCHDOG_MS), str(CHILD_PERIOD_S)],
        stdout=subprocess.PIPE, env={**stack.env, "PYTHONPATH": str(REPO)}, text=True,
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
        last_command = float(child.stdout.read().split()[-1])
        while stack.peer.get("motor.left.target") != [0]:
            if time.monotonic() - killed > 5:
                raise TimeoutError("the robot never stopped")
        stopped = time.monotonic()
        return (stopped - killed) * 1000, (stopped - last_command) * 1000
    finally:
        child.kill()
        child.wait(5)
        child.stdout.close()



def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--writes", type=int, default=500, help="set_wheels calls (500)")
    parser.add_argument("--reads", type=int, default=100, help="read calls (100)")
    parser.add_argument("--trials", type=int, default=5, help="SIGKILL stop trials (5)")
    parser.add_argument("--quick", action="store_true", help="200 writes, 30 reads, 2 trials")
    args = parser.parse_args(argv)
    if args.quick:
        args.writes, args.reads, args.trials = 200, 30, 2
    print(describe(f"aseba {deb_version('aseba')}"))
    missing = missing_components()
    if missing:
        print(f"missing {', '.join(missing)}; install with: {INSTALL}", file=sys.stderr)
        return 1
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
    print(f"after the run: {load()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
