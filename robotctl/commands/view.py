"""``robotctl view``: watch a running daemon (or ``robotctl sim --view``) learn, in a browser.

A small web server (:mod:`robotctl.view.server`, the ``view`` extra: aiohttp) in its own process,
talking to the controller only through its control socket. Loopback by default; any other
``--bind`` prints an access token that every request must present.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys
from pathlib import Path

from robotctl.commands.ctl import candidates

HELP = ("serve a live view of a running daemon in the browser: the camera with the classified "
        "colours, the value surface, the learning curve, pause/resume/reset-done/stop")
EXAMPLE = "robotctl view --socket /run/robotctl/robotctl.sock --port 8780  # then open http://127.0.0.1:8780/"
DEFAULT_PORT = 8780
INSTALL = "pip install -e '.[view]'"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--socket", type=Path, default=None,
                   help="the daemon's control socket (default: found as robotctl ctl finds it, "
                   "from --config or where robotctl run puts it; robotctl sim --view prints "
                   "its own)")
    p.add_argument("--config", type=Path, default=None, metavar="FILE",
                   help="the daemon's config, whose [daemon] table names its socket")
    p.add_argument("--port", type=int, default=DEFAULT_PORT,
                   help=f"TCP port (default {DEFAULT_PORT}; 0 picks a free one)")
    p.add_argument("--bind", default="127.0.0.1", metavar="ADDRESS",
                   help="address to listen on (default 127.0.0.1, this machine only); any "
                   "other, e.g. 0.0.0.0, prints an access token every request must present")


def run(args: argparse.Namespace) -> int:
    try:
        import aiohttp  # noqa: F401  (the view extra)
    except ImportError:
        print(f"robotctl view: error: needs the view extra (aiohttp): {INSTALL}", file=sys.stderr)
        return 2
    from robotctl.errors import ConfigError
    from robotctl.view.server import check_bind, serve

    if not 0 <= args.port <= 65535:
        raise ConfigError(f"--port: expected 0 to 65535, got {args.port}")
    bind = check_bind(args.bind)

    def announce(line: str) -> None:
        print(line, flush=True)

    try:
        # where a daemon is, else where one would be: the view waits for it (unreachable)
        looked = candidates(args.config, dict(os.environ))
        socket = args.socket or next((p for p in looked if p.exists()), looked[0])
        asyncio.run(serve(socket, bind=bind, port=args.port,
                          announce=announce))
    except KeyboardInterrupt:
        print("robotctl view: stopped (the robot goes on)", file=sys.stderr)
    return 0
