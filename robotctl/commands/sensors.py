"""``robotctl sensors``: print sensor readings, one line per read (JSON lines with ``--json``)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys

from drivers.base import Sensors, clock_for, open_driver
from robotctl.common.checks import require, within

MAX_WATCH_S = 86400.0  # --seconds: a day of readings at most

HELP = "print sensor readings, one line per read, until --seconds have passed or Ctrl-C"
EXAMPLE = "robotctl sensors --driver 'khepera+serial:///dev/ttyUSB0?baud=38400' --json --rate 5"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--driver", required=True, metavar="URL",
                   help="robot link, e.g. khepera+serial:///dev/ttyUSB0?baud=38400 or sim://centre")
    p.add_argument("--seconds", type=float, default=None,
                   help="stop after this many seconds, in (0, 86400] (default: run until "
                   "Ctrl-C)")
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    p.add_argument("--rate", type=float, default=10.0, metavar="HZ",
                   help="reads per second, at most (default 10)")


def format_sensors(s: Sensors) -> str:
    """One human-readable line: the time and every sensor the reading has."""
    parts = [f"t {s.time_s:.3f} s"]
    for name in ("proximity", "ground", "acceleration", "ambient"):
        values = getattr(s, name)
        if values:
            parts.append(f"{name} " + " ".join(f"{v:g}" for v in values))
    parts.append(f"wheels {s.wheel_speeds[0]:+.3f} {s.wheel_speeds[1]:+.3f}")
    if s.odometry is not None:
        x, y, heading = s.odometry
        parts.append(f"odometry x {x:+.4f} m y {y:+.4f} m heading {heading:+.3f} rad")
    if s.range_scan:
        parts.append(f"range_scan {len(s.range_scan)} beams, nearest {min(s.range_scan):.3f} m")
    return " | ".join(parts)


def run(args: argparse.Namespace) -> int:
    require("--rate", args.rate, within(args.rate, 0, 1000) and args.rate > 0,
            "reads per second in (0, 1000]")
    require("--seconds", args.seconds, args.seconds is None or (
        within(args.seconds, 0, MAX_WATCH_S) and args.seconds > 0),
        f"a duration in (0, {MAX_WATCH_S:g}] s")
    with open_driver(args.driver) as driver:  # close() stops the motors on every way out
        clock = clock_for(driver)
        # read number `slot` is due at start + slot / rate: one division per slot, not a running
        # sum or `slot * period`, so the due times and the last slot do not drift with rounding
        start, slot = clock.now(), 0
        try:
            while args.seconds is None or slot / args.rate < args.seconds:
                wait = start + slot / args.rate - clock.now()
                if wait > 0:
                    clock.sleep(wait)
                s = driver.read()
                line = json.dumps(dataclasses.asdict(s)) if args.json else format_sensors(s)
                print(line, flush=True)
                # reads slower than the rate: skip the slots already past instead of bursting
                slot = max(slot + 1, math.ceil((clock.now() - start) * args.rate))
        except BrokenPipeError:
            # the reader went away (`| head`): end quietly; keep Python from complaining at exit
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0
