"""The ``robotctl`` command: one subcommand per module in :mod:`robotctl.commands`.

Every subcommand module (``tune-rf``: ``tune_rf.py``) provides ``HELP`` (one line), ``EXAMPLE``
(a command line), ``add_arguments(parser)`` and ``run(args) -> int``. Errors robotctl raises on
purpose end the process with one line on stderr and exit status 1; SIGTERM unwinds like Ctrl-C so
that every ``finally`` (and with it every ``Driver.close()``) runs and the motors stop.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import signal
import sys
from collections.abc import Sequence

from robotctl import __version__
from robotctl.errors import MissingExtra, RobotctlError

COMMANDS = (
    "sim", "run", "ctl", "view", "profile", "calibrate", "plot", "drive", "sensors", "record",
    "evaluate", "tune", "tune-rf", "teleop", "experiment",
)

log = logging.getLogger("robotctl")


class Terminated(KeyboardInterrupt):
    """Raised in the main thread on SIGTERM, so shutdown takes the same path as Ctrl-C."""


def _on_sigterm(signum: int, frame: object) -> None:
    raise Terminated(f"signal {signum}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="robotctl",
        description="On-board reinforcement-learning controller for small mobile robots.",
        epilog="example: robotctl sim --task centre --learner wirefit --out runs/demo",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    parser.add_argument("--version", action="version", version=f"robotctl {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        module = importlib.import_module(f"robotctl.commands.{name.replace('-', '_')}")
        p = sub.add_parser(
            name,
            help=module.HELP,
            description=module.HELP,
            epilog=f"example: {module.EXAMPLE}",
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
    )
    # Ctrl-C and SIGTERM both unwind through every finally; SIGINT is reset because a shell may
    # have started us with it ignored (a background job).
    previous = signal.signal(signal.SIGTERM, _on_sigterm), signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return args._run(args)
    except MissingExtra as e:  # not the input's fault: exit 2, as argparse's usage errors
        print(f"robotctl {args.command}: {e}", file=sys.stderr)
        return 2
    except RobotctlError as e:
        print(f"robotctl {args.command}: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as e:
        why = "terminated" if isinstance(e, Terminated) else "interrupted"
        with contextlib.suppress(OSError):  # a hung-up terminal cannot be told
            print(f"robotctl {args.command}: {why}; motors stopped", file=sys.stderr)
        return 130 if why == "interrupted" else 143
    finally:
        signal.signal(signal.SIGTERM, previous[0])
        signal.signal(signal.SIGINT, previous[1])


if __name__ == "__main__":
    sys.exit(main())
