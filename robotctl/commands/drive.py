"""``robotctl drive``: hold a wheel command for a few seconds, then stop."""

from __future__ import annotations

import argparse
import math

from drivers.base import check_wheel, clock_for, open_driver
from robotctl.common.checks import MAX_DURATION_S, require, within
from robotctl.errors import ConfigError

HELP = "drive the wheels at fixed normalised speeds for a few seconds, then stop"
EXAMPLE = ("robotctl drive --driver 'khepera+serial:///dev/ttyUSB0?baud=38400' "
           "--left 0.3 --right 0.3 --seconds 2")
RESEND_S = 0.2  # the command is re-sent this often while it is held


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--driver", required=True, metavar="URL",
                   help="robot link, e.g. khepera+serial:///dev/ttyUSB0?baud=38400 or sim://centre")
    p.add_argument("--left", type=float, required=True, help="left wheel speed in [-1, 1]")
    p.add_argument("--right", type=float, required=True, help="right wheel speed in [-1, 1]")
    p.add_argument("--seconds", type=float, required=True,
                   help=f"how long to hold the command, s, in (0, {MAX_DURATION_S:g}]")


def run(args: argparse.Namespace) -> int:
    # every value is checked before the link is opened: a bad one never moves the robot
    try:
        left, right = check_wheel("--left", args.left), check_wheel("--right", args.right)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    require("--seconds", args.seconds, within(args.seconds, 0, MAX_DURATION_S)
            and args.seconds > 0, f"a duration in (0, {MAX_DURATION_S:g}] s")
    # resends planned up front, each slept to its own deadline: the loop ends after a fixed count
    # whatever the clock's resolution, and late wake-ups on a real clock do not add up
    resends = max(1, math.ceil(args.seconds / RESEND_S - 1e-9))
    with open_driver(args.driver) as driver:  # close() stops the motors on every way out
        clock = clock_for(driver)
        driver.set_wheels(left, right)
        start = clock.now()
        for k in range(1, resends + 1):
            clock.sleep(start + min(k * RESEND_S, args.seconds) - clock.now())
            if k < resends:
                driver.set_wheels(left, right)
        driver.stop()
    print(f"drove left {left:+.2f} right {right:+.2f} for {args.seconds:g} s; stopped")
    return 0
