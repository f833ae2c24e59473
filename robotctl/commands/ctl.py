"""``robotctl ctl``: talk to a running daemon through its control socket."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from robotctl.daemon.control import COMMANDS, request

HELP = "send status, pause, resume, stop or reset-done to a running robotctl daemon"
EXAMPLE = "robotctl ctl status --socket /run/robotctl/robotctl.sock"


def default_socket() -> Path:
    """``$RUNTIME_DIRECTORY/robotctl.sock``, else systemd's /run/robotctl/robotctl.sock."""
    runtime = os.environ.get("RUNTIME_DIRECTORY", "/run/robotctl").split(":")[0]
    return Path(runtime) / "robotctl.sock"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("request", metavar="COMMAND", choices=COMMANDS,
                   help=f"what to ask the daemon: {', '.join(COMMANDS)}")
    p.add_argument("--socket", type=Path, default=None,
                   help="control socket (default $RUNTIME_DIRECTORY/robotctl.sock or "
                   "/run/robotctl/robotctl.sock)")
    p.add_argument("--json", action="store_true", help="print the daemon's answer as JSON")
    p.add_argument("--timeout", type=float, default=5.0, help="seconds to wait (default 5)")


def describe(answer: dict) -> str:
    """One readable line of a daemon's answer."""
    if not answer.get("ok"):
        return f"{answer.get('command', '?')}: refused: {answer.get('error')}"
    parts = [f"{answer.get('state', '?')}", f"episode {answer.get('episode', '-')}",
             f"step {answer.get('step', '-')}",
             f"drop rate {100 * (answer.get('drop_rate') or 0):.1f}%",
             f"link {answer.get('link', '?')}"]
    if answer.get("last_loop_ms") is not None:
        parts.append(f"loop {answer['last_loop_ms']:.2f} ms")
    if answer.get("paused"):
        parts.append("paused")
    if answer.get("waiting_reset"):
        parts.append(f"waiting: {answer['waiting_reset']}")
    if answer.get("error"):
        parts.append(f"last error: {answer['error']}")
    return ", ".join(parts)


def run(args: argparse.Namespace) -> int:
    answer = request(args.socket or default_socket(), args.request, timeout_s=args.timeout)
    print(json.dumps(answer) if args.json else f"{args.request}: {describe(answer)}")
    return 0 if answer.get("ok") else 1
