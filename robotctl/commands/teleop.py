"""``robotctl teleop``: drive the corridor task's discrete moves from the keyboard, recording
the supervisor table (seeds 001/002's remote-controlled run), or supervise learning.

Arrow keys in a terminal (curses; works over ssh): Up Forward, Right/Left turn 45 degrees,
Down or space Stop; ``r`` starts again from the episode start, ``q`` quits. Every move is
carried out to completion, then the screen shows the new state's bits and what it allows; a
masked move is refused, not driven. Each (state, action) pair is appended to ``--record``'s
table (kept if the file already holds one) and the file is rewritten after every move, so a
lost terminal loses nothing. Releasing control in any way (q, Ctrl-C, SIGTERM, a hung-up
terminal) stops the robot: the env closes the driver, which stops the motors first.

With ``--learn DIR`` the robot learns (tabular Q with the supervisor table, ``[explore]``'s
``p_supervisor`` and epsilon schedule, a run directory as ``robotctl sim`` makes) and the person
sees every move it chose before it is carried out: Enter accepts it, ``v`` vetoes it (the robot
stops instead), an arrow key replaces it with the person's own move (appended to the table
too), ``+`` / ``-`` add or take ``REWARD_STEP`` to or from the step's reward. The store records
each as such (``run.db``'s ``interventions``), beside the supervisor table's own choices.
"""

from __future__ import annotations

import argparse
import contextlib
import curses
import dataclasses
import os
import signal
from collections.abc import Callable
from pathlib import Path

import numpy as np

from robotctl.commands import check_out
from robotctl.errors import ConfigError, RobotctlError
from robotctl.loop.env import RobotEnv
from robotctl.loop.explore import Choice, Reviewed
from robotctl.runs.build import build, build_env
from robotctl.runs.config import RunConfig, load_config
from robotctl.supervised.actions import ACTIONS, action_code, action_vector
from robotctl.supervised.deds import Deds
from robotctl.supervised.supervisor import SupervisorTable

HELP = "drive the corridor task's moves with the arrow keys and record a supervisor table"
EXAMPLE = "robotctl teleop --driver 'sim://corridor?seed=0' --record supervisor.json"
REWARD_STEP = 100.0  # what one + or - adds to a step's reward
KEYS = {curses.KEY_UP: "forward", curses.KEY_RIGHT: "right", curses.KEY_LEFT: "left",
        curses.KEY_DOWN: "stop", ord(" "): "stop"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--driver", required=True, metavar="URL",
                   help="robot link, e.g. sim://corridor or thymio+dbus://session/thymio-II")
    p.add_argument("--record", required=True, type=Path, metavar="FILE",
                   help="supervisor table (JSON) to append the driven (state, action) pairs to")
    p.add_argument("--config", type=Path, default=None,
                   help="TOML file ([corridor]: scale, state layout, goal; [explore] and "
                   "[tabular] with --learn)")
    p.add_argument("--learn", type=Path, default=None, metavar="DIR",
                   help="let the robot learn into run directory DIR while you accept (Enter), "
                   "veto (v), replace (arrows) or reward (+/-) each of its moves")
    p.add_argument("--episodes", type=int, default=1, help="with --learn: episodes (default 1)")
    p.add_argument("--force", action="store_true", help="with --learn: replace a run in DIR")


def run(args: argparse.Namespace) -> int:
    check_out(args.record, [args.config] if args.config else [], "--record")
    base = load_config(args.config)
    config = dataclasses.replace(base, run=dataclasses.replace(
        base.run, task="corridor", driver=args.driver, clock="lockstep"))
    source = str(args.config or "defaults")
    previous = signal.signal(signal.SIGHUP, _hung_up(signal.getsignal(signal.SIGTERM)))
    try:
        if args.learn is not None:
            return _learn(args, config, source)
        with build_env(config, source=source) as env:
            table = (SupervisorTable.load(args.record, env.task.deds) if args.record.exists()
                     else SupervisorTable(env.task.deds))
            recorded = _in_curses(lambda screen: _drive(screen, env, table, args.record))
    finally:
        signal.signal(signal.SIGHUP, previous)
    print(f"recorded {recorded} moves into {args.record}; motors stopped")
    return 0


def _hung_up(terminate: Callable) -> Callable:
    """A SIGHUP handler: the terminal is gone, so stdout and stderr go to /dev/null (a write or
    the interpreter's last flush to a hung-up pty would fail, and turn exit 143 into 120), then
    it unwinds like SIGTERM, through ``terminate``: the handler robotctl.cli installed."""
    def handler(signum: int, frame: object) -> None:
        null = os.open(os.devnull, os.O_WRONLY)
        for fd in (1, 2):
            os.dup2(null, fd)
        os.close(null)
        terminate(signum, frame)
    return handler


class Released(RobotctlError):
    """The person quit a supervised learning session (q)."""


def _learn(args: argparse.Namespace, config: RunConfig, source: str) -> int:
    if args.episodes < 1:
        raise ConfigError(f"--episodes: expected an integer >= 1, got {args.episodes}")
    config = dataclasses.replace(
        config,
        run=dataclasses.replace(config.run, learner="tabular", episodes=args.episodes,
                                eval_episodes=0),
        explore=dataclasses.replace(config.explore, mode="supervised",
                                    supervisor=str(args.record) if args.record.exists() else ""))
    with build(config, out=args.learn, force=args.force, source=source) as run:
        table = (SupervisorTable.load(args.record, run.env.task.deds) if args.record.exists()
                 else SupervisorTable(run.env.task.deds))

        def session(screen: curses.window) -> str:
            run.controller.review = CursesReview(screen, run.env.task.deds, table, args.record)
            try:
                run.execute()
            except Released:
                return "released"
            return "finished"

        how = _in_curses(session)
    print(f"learning {how}; {args.learn}/run.db holds it; motors stopped")
    return 0


class CursesReview:
    """The person's side of ``--learn``: every chosen move is shown and waits for a key."""

    def __init__(self, screen: curses.window, deds: Deds, table: SupervisorTable,
                 path: Path) -> None:
        self.screen, self.deds, self.table, self.path = screen, deds, table, path
        screen.keypad(True)

    def review(self, state: np.ndarray, choice: Choice, *, episode: int, step: int) -> Reviewed:
        code = int(np.asarray(state).reshape(-1)[0])
        proposed = ACTIONS[action_code(choice.action)]
        added, message = 0.0, ""
        while True:
            s = self.screen
            s.clear()
            s.addstr(0, 0, "Enter accept, v veto, arrows: your move, +/- reward, q quit")
            s.addstr(2, 0, f"episode {episode + 1} step {step + 1}")
            s.addstr(3, 0, f"state {self.deds.describe(code)}")
            s.addstr(4, 0, f"proposed: {proposed} ({choice.source})  added reward: {added:+g}")
            s.addstr(5, 0, message)
            s.refresh()
            key = s.getch()
            if key in (ord("q"), -1):
                raise Released("released by the person")
            if key in (10, 13, curses.KEY_ENTER):
                return Reviewed(choice.action, choice.source, None, added)
            if key == ord("v"):
                return Reviewed(action_vector(0), "person", choice.action, added)
            if key in (ord("+"), ord("-")):
                added += REWARD_STEP if key == ord("+") else -REWARD_STEP
                continue
            name = KEYS.get(key)
            if name is None:
                message = f"unknown key {key}"
            elif not self.deds.allowed(code)[ACTIONS.index(name)]:
                message = f"{name} is masked here"
            else:
                self.table.record(code, ACTIONS.index(name))
                self.table.save(self.path)
                return Reviewed(action_vector(ACTIONS.index(name)), "person", None, added)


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
