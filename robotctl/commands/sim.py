"""``robotctl sim``: a headless simulated learning run into a run directory."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import sys
import time
from pathlib import Path

from robotctl.common.progress import Progress
from robotctl.daemon.control import ControlServer
from robotctl.daemon.live import ControlFailed, LiveRun, StopRequested
from robotctl.errors import ConfigError, ControlError
from robotctl.learners import LEARNERS
from robotctl.loop.controller import EpisodeResult
from robotctl.plots import learning_curve
from robotctl.runs.build import build, stored_config
from robotctl.runs.config import CLOCKS, RunConfig, load_config
from robotctl.runs.rf_params import with_rf_params
from robotctl.runs.run import SUMMARY, TIMING
from robotctl.tasks import RF_TASKS, TASKS

HELP = (
    "learn a task in the pymunk simulator, headless; writes run.db, summary.json, timing.json, "
    "checkpoint.npz and learning_curve.png to the run directory --out"
)
EXAMPLE = "robotctl sim --task centre --learner wirefit --episodes 30 --seed 0 --out runs/demo"
FLAGS = ("task", "learner", "episodes", "eval_episodes", "seed", "clock")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--task", choices=TASKS, default=None, help="task to learn (default centre)")
    p.add_argument("--learner", choices=LEARNERS, default=None,
                   help="learner (default wirefit; random is the baseline)")
    p.add_argument("--episodes", type=int, default=None, help="episodes to run (default 30)")
    p.add_argument("--eval-episodes", type=int, default=None,
                   help="greedy evaluation episodes after training: no exploration, no "
                   "learning, starts of their own (default 16; 0 skips it)")
    p.add_argument("--seed", type=int, default=None,
                   help="seed of every random choice, >= 0 (default 0)")
    p.add_argument("--clock", choices=CLOCKS, default=None,
                   help="lockstep: learn every experience, deterministic (default); realtime: "
                   "wall-clock timing, the learner in the background drops when busy")
    p.add_argument("--out", type=Path, default=None,
                   help="run directory (default runs/<task>-<learner>-seed<seed>)")
    p.add_argument("--config", type=Path, default=None,
                   help="TOML file of run parameters (tables [run], [loop], [centre], "
                   "[wirefit], [raster], [explore]); flags override [run]")
    p.add_argument("--rf-params", type=Path, default=None, metavar="FILE",
                   help="RF parameters for the task's reward (obstacle, wall), e.g. from "
                   "robotctl tune-rf --json FILE; stored with the run's configuration")
    p.add_argument("--baseline", choices=("random",), default=None,
                   help="also run the random policy with the same seed into "
                   "<out>/baseline-random and plot it alongside")
    p.add_argument("--view", action="store_true",
                   help="serve the daemon's control socket while learning, so that "
                   "'robotctl view --socket PATH' can show the run (and pause, resume or stop "
                   "it); add --clock realtime to watch it at the robot's pace")
    p.add_argument("--socket", type=Path, default=None, metavar="PATH",
                   help="with --view: the control socket (default <out>/robotctl.sock)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--resume", action="store_true",
                      help="continue the interrupted run in --out with its own configuration "
                      "(refused, run.db untouched, if its checkpoints are gone)")
    mode.add_argument("--force", action="store_true",
                      help="replace the run already in --out, once the new run's driver, "
                      "camera, task and learner are ready (a bad config deletes nothing)")


def with_flags(config: RunConfig, args: argparse.Namespace) -> RunConfig:
    """``config`` with the ``[run]`` values the command-line flags give."""
    run = config.run
    for name in FLAGS:
        value = getattr(args, name)
        if value is not None:
            try:
                run = dataclasses.replace(run, **{name: value})
            except ConfigError as e:
                why = str(e).removeprefix(name)  # the message names the field: name the flag
                raise ConfigError(f"--{name.replace('_', '-')}{why}") from None
    return dataclasses.replace(config, run=run)


def _given(config: RunConfig, args: argparse.Namespace) -> RunConfig:
    """``config`` with the flags and the ``--rf-params`` file applied."""
    config = with_flags(config, args)
    return with_rf_params(config, args.rf_params) if args.rf_params else config


def _config(args: argparse.Namespace, out: Path) -> RunConfig:
    if not args.resume:
        return _given(load_config(args.config), args)
    if not (out / "run.db").exists():
        raise ConfigError(f"{out}: nothing to resume (no run.db)")
    stored = stored_config(out)
    given = _given(load_config(args.config) if args.config else stored, args)
    if given != stored:
        raise ConfigError(f"{out}: --resume continues the run with its own configuration; "
                          "leave out --config and flags that change it")
    return stored


def run(args: argparse.Namespace) -> int:
    preview = with_flags(load_config(args.config) if not args.resume else RunConfig(), args)
    if args.rf_params and preview.run.task not in RF_TASKS:
        raise ConfigError(f"--rf-params: the {preview.run.task} task has no RF expression "
                          f"(tasks with one: {', '.join(RF_TASKS)})")
    spec = preview.run
    out = args.out or Path("runs") / f"{spec.task}-{spec.learner}-seed{spec.seed}"
    config = _config(args, out)
    runs = {config.run.learner: (out, config)}
    if args.baseline and args.baseline != config.run.learner:
        baseline = dataclasses.replace(
            config, run=dataclasses.replace(config.run, learner=args.baseline))
        runs[args.baseline] = (out / f"baseline-{args.baseline}", baseline)
    if args.socket is not None and not args.view:
        raise ConfigError("--socket: only with --view")
    summaries = {}
    with contextlib.ExitStack() as stack:
        live = None
        if args.view:
            live = LiveRun(config.loop, realtime=config.run.clock == "realtime")
            stack.callback(live.close)
            path = args.socket or out / "robotctl.sock"
            if args.socket is None:
                out.mkdir(parents=True, exist_ok=True)
            stack.enter_context(ControlServer(path, mode=config.daemon.socket_mode,
                                              handle=live.handle, on_failure=live.fail))
            print(f"control socket {path}: watch with: robotctl view --socket {path}",
                  file=sys.stderr, flush=True)
        for learner, (folder, cfg) in runs.items():
            source = str(args.config) if args.config else "defaults"
            with build(cfg, out=folder, resume=args.resume, force=args.force,
                       source=source) as r:
                done = len(r.results)
                progress = Progress(cfg.run.episodes, f"{learner:>8}")
                if done:
                    progress.update(done, f"resumed after {done} episodes")

                evaluating = Progress(cfg.run.eval_episodes, f"{'greedy':>8}")

                def show(e: EpisodeResult, progress: Progress = progress,
                         evaluating: Progress = evaluating, last: int = cfg.run.episodes) -> None:
                    progress.update(e.index + 1, f"{figure(e)} {e.outcome:<7} p_rnd "
                                    f"{e.explore_p:.2f}")
                    if e.index + 1 == last:
                        evaluating.start = time.monotonic()  # the evaluation's clock starts now

                def shown(e: EpisodeResult, progress: Progress = evaluating) -> None:
                    progress.update(e.index + 1, f"{figure(e)} {e.outcome:<7}")

                if live is not None:
                    live.attach(r)
                    live.set_status(state="running", link="connected", run=str(folder))
                try:
                    summaries[learner] = r.execute(on_episode=show, on_evaluation=shown)
                except StopRequested:
                    print(f"robotctl sim: stopped by the stop command; motors stopped, "
                          f"{folder} keeps the finished episodes (--resume continues)",
                          file=sys.stderr)
                    return 0
                except ControlFailed as e:
                    raise ControlError(f"{path}: {e}; motors stopped, {folder} keeps the "
                                       "finished episodes (--resume continues)") from e
                finally:
                    if live is not None:
                        live.attach(None)
    learning_curve({k: v for k, v in summaries.items()}, out / "learning_curve.png",
                   title=f"{config.run.task}, seed {config.run.seed}, {config.run.clock}")
    episodes = config.run.episodes
    first = max(1, episodes - 4)
    returns = config.run.task in RF_TASKS
    name, key, mean = (("return", "return", "mean_return") if returns else
                       ("final distance", "final_distance", "mean_final_distance"))
    for learner, (folder, _) in runs.items():
        summary = summaries[learner]
        timing = json.loads((folder / TIMING).read_text())
        evaluation = summary["evaluation"]
        greedy = "" if evaluation is None or evaluation.get(mean) is None else (
            f"greedy {evaluation[mean]:.4f} over {evaluation['episodes']} evaluation episodes; ")
        print(
            f"{learner}: mean {name} over episodes {first}-{episodes}: "
            f"{tail_mean(summary, first, episodes, key):.4f}; {greedy}"
            f"{summary['experiences_learned']}/{summary['experiences_offered']} experiences "
            f"learned; {timing['cpu_ms_per_step']:.2f} ms CPU per step; {summary['wall_s']:.1f} s"
        )
    print(f"wrote {out}/run.db, {SUMMARY}, learning_curve.png, checkpoint.npz")
    return 0


def figure(e: EpisodeResult) -> str:
    """An episode's figure for a progress line: its final distance, or its return for a task
    without a distance."""
    if e.final_distance == e.final_distance:
        return f"final {e.final_distance:.3f}"
    return f"return {e.return_:.0f}" if e.return_ == e.return_ else "final   n/a"


def tail_mean(summary: dict, first: int, last: int, key: str = "final_distance") -> float:
    """Mean ``key`` (``final_distance`` or ``return``) over episodes ``first``..``last``
    (1-based, inclusive), ignoring episodes without one (NaN if none has)."""
    rows = [e[key] for e in summary["episodes"]
            if first <= e["index"] + 1 <= last and e[key] is not None]
    return sum(rows) / len(rows) if rows else float("nan")
