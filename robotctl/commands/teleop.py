"""``robotctl teleop``: drive the corridor task's discrete moves from the keyboard, recording
the supervisor table (seeds 001/002's remote-controlled run).

Arrow keys in a terminal (curses; works over ssh): Up Forward, Right/Left turn 45 degrees,
Down or space Stop; ``r`` starts again from the episode start, ``q`` quits. Every move is
carried out to completion, then the screen shows the new state's bits and what it allows; a
masked move is refused, not driven. Each (state, action) pair is appended to ``--record``'s
table (kept if the file already holds one) and the file is rewritten after every move, so a
lost terminal loses nothing. Releasing control in any way (q, Ctrl-C, SIGTERM, a hung-up
terminal) stops the robot: the env closes the driver, which stops the motors first.
"""

from __future__ import annotations

import argparse
import contextlib
import curses
import dataclasses
import signal
from collections.abc import Callable
from pathlib import Path

from robotctl.build import build_env
from robotctl.commands import check_out
from robotctl.config import load_config
from robotctl.deds import ACTIONS
from robotctl.env import RobotEnv
from robotctl.supervisor import SupervisorTable
from robotctl.tasks.corridor import action_vector

HELP = "drive the corridor task's moves with the arrow keys and record a supervisor table"
EXAMPLE = "robotctl teleop --driver 'sim://corridor?seed=0' --record supervisor.json"
KEYS = {curses.KEY_UP: "forward", curses.KEY_RIGHT: "right", curses.KEY_LEFT: "left",
        curses.KEY_DOWN: "stop", ord(" "): "stop"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--driver", required=True, metavar="URL",
                   help="robot link, e.g. sim://corridor or thymio+dbus://session/thymio-II")
    p.add_argument("--record", required=True, type=Path, metavar="FILE",
                   help="supervisor table (JSON) to append the driven (state, action) pairs to")
    p.add_argument("--config", type=Path, default=None,
                   help="TOML file ([corridor]: scale, state layout, goal)")


def run(args: argparse.Namespace) -> int:
    check_out(args.record, [args.config] if args.config else [], "--record")
    base = load_config(args.config)
    config = dataclasses.replace(base, run=dataclasses.replace(
        base.run, task="corridor", driver=args.driver, clock="lockstep"))
    # a hung-up terminal unwinds like SIGTERM: the handler robotctl.cli installed for it
    previous = signal.signal(signal.SIGHUP, signal.getsignal(signal.SIGTERM))
    try:
        with build_env(config, source=str(args.config or "defaults")) as env:
            table = (SupervisorTable.load(args.record, env.task.deds) if args.record.exists()
                     else SupervisorTable(env.task.deds))
            recorded = _in_curses(lambda screen: _drive(screen, env, table, args.record))
    finally:
        signal.signal(signal.SIGHUP, previous)
    print(f"recorded {recorded} moves into {args.record}; motors stopped")
    return 0


def _in_curses(body: Callable[[curses.window], int]) -> int:
    """``curses.wrapper`` that also restores a terminal that is gone (a hang-up) without
    masking why the body ended."""
    screen = curses.initscr()
    try:
        curses.noecho()
        curses.cbreak()
        return body(screen)
    finally:
        for undo in (lambda: screen.keypad(False), curses.nocbreak, curses.echo, curses.endwin):
            with contextlib.suppress(curses.error):
                undo()


def _drive(screen: curses.window, env: RobotEnv, table: SupervisorTable, path: Path) -> int:
    """The key loop; returns the number of moves recorded."""
    deds = env.task.deds
    screen.keypad(True)
    state, _ = env.reset()
    recorded, message, done = 0, "", False
    while True:
        code = int(state[0])
        allowed = [a for a, ok in zip(ACTIONS, deds.allowed(code), strict=True) if ok]
        screen.clear()  # a full repaint: every line reaches the terminal whole (over ssh too)
        screen.addstr(0, 0, "Up forward, Left/Right turn 45 deg, Down stop, r restart, q quit")
        screen.addstr(2, 0, f"state {deds.describe(code)}")
        screen.addstr(3, 0, f"allowed: {', '.join(allowed)}")
        screen.addstr(4, 0, f"moves recorded: {recorded}  {message}")
        screen.refresh()
        key = screen.getch()
        if key in (ord("q"), -1):  # -1: the terminal is gone
            return recorded
        if key == ord("r"):
            state, _ = env.reset()
            message, done = "restarted", False
            continue
        name = KEYS.get(key)
        if name is None:
            message = f"unknown key {key}"
            continue
        if done:
            message = "episode over: r restarts, q quits"
            continue
        if name not in allowed:
            message = f"{name} is masked here"
            continue
        action = ACTIONS.index(name)
        state, _, done, truncated, info = env.step(action_vector(action))
        table.record(code, action)
        table.save(path)
        recorded += 1
        done = done or truncated
        message = f"{name}: {info['outcome'] or 'done'}"
