"""``robotctl ctl``: talk to a running daemon through its control socket.

Which socket, without ``--socket``: the one ``[daemon]`` names (in ``--config FILE``, else the
defaults ``run_dir = "run"``, ``socket = "robotctl.sock"``), looked for where ``robotctl run``
would put it in this environment (``$RUNTIME_DIRECTORY``, else its run directory under
``$STATE_DIRECTORY`` or the current directory), then in systemd's ``/run/robotctl``, then in the
run directory. The first that exists is used; when none does, the error names every place
looked at. So ``robotctl ctl status`` finds ``robotctl run --config robotctl.toml`` started in the
same directory with the example config, and the systemd service.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path

from robotctl.daemon.control import COMMANDS, MAX_TIMEOUT_S, request
from robotctl.daemon.service import Paths
from robotctl.errors import ConfigError, ControlError
from robotctl.runs.config import RunConfig, load_config

HELP = "send status, pause, resume, stop or reset-done to a running robotctl daemon"
EXAMPLE = "robotctl ctl status --config /etc/robotctl/robotctl.toml"
SYSTEMD_RUNTIME = Path("/run/robotctl")  # the service's RuntimeDirectory=robotctl


def candidates(config: Path | None, environ: dict[str, str]) -> list[Path]:
    """The sockets to try, in order (see the module docstring); ConfigError for a bad config."""
    cfg = load_config(config) if config is not None else RunConfig()
    without_runtime = {k: v for k, v in environ.items() if k != "RUNTIME_DIRECTORY"}
    found = [Paths.resolve(cfg, environ).socket, SYSTEMD_RUNTIME / cfg.daemon.socket,
             Paths.resolve(cfg, without_runtime).socket]
    return list(dict.fromkeys(found))  # in order, each once


def find_socket(config: Path | None, environ: dict[str, str]) -> Path:
    """The first of :func:`candidates` that exists; ControlError naming them all if none does."""
    looked = candidates(config, environ)
    for path in looked:
        if path.exists():
            return path
    where = f" (from {config})" if config is not None else ""
    raise ControlError(f"no control socket at {', '.join(map(str, looked))}{where} (is robotctl "
                       "run running? --config FILE or --socket PATH names it)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("request", metavar="COMMAND", choices=COMMANDS,
                   help=f"what to ask the daemon: {', '.join(COMMANDS)}")
    p.add_argument("--socket", type=Path, default=None,
                   help="control socket (default: found as --config says, else in "
                   "$RUNTIME_DIRECTORY, /run/robotctl or ./run)")
    p.add_argument("--config", type=Path, default=None,
                   help="the daemon's TOML file: ask the socket its [daemon] table names")
    p.add_argument("--json", action="store_true", help="print the daemon's answer as JSON")
    p.add_argument("--timeout", type=float, default=5.0,
                   help=f"seconds for the whole exchange, at most {MAX_TIMEOUT_S:g} (default 5)")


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
    if not (math.isfinite(args.timeout) and 0 < args.timeout <= MAX_TIMEOUT_S):
        raise ConfigError(f"--timeout: expected seconds > 0 and <= {MAX_TIMEOUT_S:g}, got "
                          f"{args.timeout!r}")
    if args.socket is not None and args.config is not None:
        raise ConfigError("--socket and --config: expected one of them, got both")
    path = args.socket or find_socket(args.config, dict(os.environ))
    answer = request(path, args.request, timeout_s=args.timeout)
    print(json.dumps(answer) if args.json else f"{args.request}: {describe(answer)}")
    return 0 if answer.get("ok") else 1
