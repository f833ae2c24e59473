"""``robotctl profile``: latency of every stage of the control step, learner idle then busy.

Builds the run with :func:`robotctl.runs.build.build` (no run directory, the realtime clock) on the
robot ``--driver`` names, runs the agent loop for ``--seconds``, half with the learner idle and
half learning, and reports p50/p90/p99/p99.9 per stage, the loop time beyond the action, the age
of the sensing when its wheel command goes out, the read of the newest model (``swap``) and the
learner's update and publication (:mod:`robotctl.profiling.profiler`): a table on stdout, the
figures as JSON (``--json``) and their histograms as a PNG (``--png``).

On the simulator the action time is 0.02 s unless ``--action-time`` or the config's
``[loop] action_time_s`` says otherwise, so that a minute holds a few thousand steps; on a robot it
is the config's (0.5 s by default). A robot's episodes start where it stands: nobody is asked to
put it back between episodes, the profile is about time, not about learning.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import math
import tomllib
from pathlib import Path

from drivers.base import SCHEMES, DriverURL
from robotctl.commands import check_out
from robotctl.common.atomic_files import write_json
from robotctl.errors import ConfigError
from robotctl.learners import LEARNERS
from robotctl.loop.env import LoopConfig
from robotctl.plots import profile_histograms
from robotctl.profiling.profiler import profile
from robotctl.profiling.report import report, table
from robotctl.runs.build import build
from robotctl.runs.config import RunConfig, load_config
from robotctl.runs.run import versions
from robotctl.tasks import TASKS
from robotctl.tasks.base import Start

HELP = (
    "time every stage of the control step on a robot or the simulator, first with the learner "
    "idle, then learning; prints a table, writes the figures as JSON and a PNG of histograms"
)
EXAMPLE = ("robotctl profile --driver 'sim://centre?seed=0' --learner wirefit --seconds 60 "
           "--json profile.json --png profile.png")
SIM_ACTION_TIME_S = 0.02
DEFAULT_SECONDS = 60.0

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--driver", default=None, metavar="URL",
                   help="robot link (sim://centre?seed=0, thymio+dbus://session/thymio-II, "
                   "khepera+serial:///dev/ttyUSB0); default the config's [run] driver, else "
                   "the simulator")
    p.add_argument("--config", type=Path, default=None,
                   help="TOML run configuration; a robot needs [run] camera and classifier")
    p.add_argument("--task", choices=TASKS, default=None, help="task (default the config's)")
    p.add_argument("--learner", choices=LEARNERS, default=None,
                   help="learner (default the config's, wirefit)")
    p.add_argument("--seconds", type=float, default=DEFAULT_SECONDS,
                   help=f"length of the profile, s, half idle and half busy (default "
                   f"{DEFAULT_SECONDS:g})")
    p.add_argument("--action-time", type=float, default=None, metavar="SECONDS",
                   help=f"action time, s (default: the config's [loop] action_time_s if it sets "
                   f"one, else {SIM_ACTION_TIME_S:g} on the simulator and "
                   f"{LoopConfig().action_time_s:g} on a robot)")
    p.add_argument("--blocks", type=int, default=1, metavar="N",
                   help="alternate N idle and N busy blocks of seconds/(2N) each, so that both "
                   "meet the same background load on a shared machine (default 1: idle, then "
                   "busy)")
    p.add_argument("--json", type=Path, required=True, metavar="FILE",
                   help="write the figures here (strict JSON)")
    p.add_argument("--png", type=Path, default=None, metavar="FILE",
                   help="write the histograms here")


class StayResetter:
    """Episodes start where the robot stands (a profile measures time, not learning)."""

    def reset(self, start: Start, *, episode: int, seed: int) -> None:
        if episode == 0:
            log.info("profile: episodes start where the robot stands (no reset prompt)")


def _sets_action_time(path: Path | None) -> bool:
    """Whether the config file gives ``[loop] action_time_s`` (load_config checked it)."""
    if path is None:
        return False
    loop = tomllib.loads(Path(path).read_text()).get("loop", {})
    return isinstance(loop, dict) and "action_time_s" in loop


def profile_config(args: argparse.Namespace) -> RunConfig:
    """The run ``args`` ask for: the config file with the flags over it and the realtime clock;
    checks every argument before anything is opened."""
    if not (math.isfinite(args.seconds) and args.seconds > 0):
        raise ConfigError(f"--seconds: expected a duration > 0 s, got {args.seconds:g}")
    if args.blocks < 1:
        raise ConfigError(f"--blocks: expected an integer >= 1, got {args.blocks}")
    check_out(args.json, (), "--json")
    if args.png is not None:
        check_out(args.png, (), "--png")
    config = load_config(args.config)
    run = config.run
    try:
        run = dataclasses.replace(
            run, clock="realtime", driver=args.driver if args.driver is not None else run.driver,
            **{k: getattr(args, k) for k in ("task", "learner") if getattr(args, k) is not None})
    except ConfigError as e:
        raise ConfigError(f"--{e}") from None
    url = DriverURL.parse(run.driver_url)
    if url.scheme not in SCHEMES:
        raise ConfigError(f"--driver {run.driver_url!r}: unknown scheme {url.scheme!r}, expected "
                          f"one of {', '.join(sorted(SCHEMES))}")
    action = args.action_time
    if action is None and not _sets_action_time(args.config) and url.scheme == "sim":
        action = SIM_ACTION_TIME_S
    loop = config.loop
    if action is not None:
        try:
            loop = dataclasses.replace(loop, action_time_s=action)
        except ConfigError as e:
            raise ConfigError(f"--action-time: {e}") from None
    return dataclasses.replace(config, run=run, loop=loop)


def run(args: argparse.Namespace) -> int:
    config = profile_config(args)
    source = str(args.config) if args.config else "defaults"
    with build(config, resetter=StayResetter(), source=source) as r:
        result = profile(r, args.seconds, blocks=args.blocks)
    for phase, samples in result.phases.items():
        if not samples.loop:
            raise ConfigError(
                f"{config.run.driver_url}: the {phase} phase timed no whole control step "
                f"({samples.steps} steps): episodes ended at once (is the landmark in view?) "
                "or --seconds is too short for the task's moves (a steering task's step takes "
                "about a second: give it a minute)")
    data = report(result, versions=versions())
    try:
        write_json(args.json, data)
    except OSError as e:
        raise ConfigError(f"--json {args.json}: cannot write: {e}") from e
    if args.png is not None:
        moves = data["motion"]["p50_ms"]
        profile_histograms(result, args.png, title=f"{data['driver']}, {data['learner']}, action "
                           f"{'-' if moves is None else f'{moves:.4g}'} ms (p50)")
    print(table(data))
    print(f"wrote {args.json}" + (f" and {args.png}" if args.png else ""))
    return 0
