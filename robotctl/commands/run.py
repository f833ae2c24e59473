"""``robotctl run``: the on-board daemon (systemd ``Type=notify``; see robotctl/service.py)."""

from __future__ import annotations

import argparse
import os
import signal
from pathlib import Path

from robotctl.daemon.service import Daemon
from robotctl.runs.config import load_config

HELP = ("learn on the robot as a daemon: resume the run in its directory, serve the control "
        "socket, notify systemd, reconnect when the link is lost; SIGTERM stops it cleanly")
EXAMPLE = "robotctl run --config /etc/robotctl/robotctl.toml"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, required=True,
                   help="TOML file: tables [run], [loop], [daemon], [centre], [wirefit], "
                   "[explore] (see systemd/robotctl.toml)")
    p.add_argument("--confirm-resets", action="store_true",
                   help="on the simulator too, wait for 'robotctl ctl reset-done' (or the view's "
                   "button) before every episode, as on a real robot; the simulator then places "
                   "the robot itself")


def _stop_once(signum: int, frame: object) -> None:
    """The first SIGTERM/SIGINT unwinds the loop; later ones must not cut the cleanup short."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    raise KeyboardInterrupt(f"signal {signum}")


def run(args: argparse.Namespace) -> int:
    config = load_config(args.config)  # every key checked before anything is opened
    daemon = Daemon(config, str(args.config), dict(os.environ),
                    confirm_resets=args.confirm_resets)
    signal.signal(signal.SIGTERM, _stop_once)
    signal.signal(signal.SIGINT, _stop_once)
    return daemon.serve()
