"""``robotctl sim``: a headless simulated learning run."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from robotctl.config import load_config
from robotctl.errors import ConfigError
from robotctl.learners import LEARNERS
from robotctl.loop import EpisodeResult
from robotctl.plots import learning_curve
from robotctl.progress import Progress
from robotctl.simrun import CLOCKS, SimRun, run_sim, tail_mean
from robotctl.tasks import TASKS

HELP = (
    "learn a task in the pymunk simulator, headless; writes summary.json, timing.json, "
    "checkpoint.npz and learning_curve.png to --out"
)
EXAMPLE = "robotctl sim --task centre --learner wirefit --episodes 30 --seed 0 --out runs/demo"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--task", choices=TASKS, default="centre", help="task to learn (default centre)")
    p.add_argument(
        "--learner",
        choices=LEARNERS,
        default="wirefit",
        help="learner (default wirefit; random is the baseline)",
    )
    p.add_argument("--episodes", type=int, default=30, help="episodes to run (default 30)")
    p.add_argument("--seed", type=int, default=0, help="seed of every random choice (default 0)")
    p.add_argument(
        "--clock",
        choices=CLOCKS,
        default="lockstep",
        help="lockstep: learn every experience, deterministic (default); realtime: "
        "wall-clock timing, the learner in the background drops when busy",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder (default runs/<task>-<learner>-seed<seed>)",
    )
    p.add_argument("--config", type=Path, default=None, help="TOML file of run parameters")
    p.add_argument(
        "--baseline",
        choices=("random",),
        default=None,
        help="also run the random policy with the same seed and plot it alongside",
    )


def run(args: argparse.Namespace) -> int:
    if args.episodes < 1:
        raise ConfigError(f"--episodes must be at least 1, got {args.episodes}")
    out = args.out or Path("runs") / f"{args.task}-{args.learner}-seed{args.seed}"
    config = load_config(args.config)
    runs = {args.learner: out}
    if args.baseline and args.baseline != args.learner:
        runs[args.baseline] = out / f"baseline-{args.baseline}"
    summaries = {}
    for learner, folder in runs.items():
        spec = SimRun(args.task, learner, args.episodes, args.seed, args.clock, config)
        progress = Progress(args.episodes, f"{learner:>8}")

        def show(e: EpisodeResult, progress: Progress = progress) -> None:
            progress.update(
                e.index + 1, f"final {e.final_distance:.3f} {e.outcome:<7} p_rnd {e.explore_p:.2f}"
            )

        summaries[learner] = run_sim(spec, folder, on_episode=show)
    learning_curve(
        summaries, out / "learning_curve.png", title=f"{args.task}, seed {args.seed}, {args.clock}"
    )
    first = max(1, args.episodes - 4)
    for learner, folder in runs.items():
        summary = summaries[learner]
        timing = json.loads((folder / "timing.json").read_text())
        print(
            f"{learner}: mean final distance over episodes {first}-{args.episodes}: "
            f"{tail_mean(summary, first, args.episodes):.4f}; {summary['experiences_learned']}/"
            f"{summary['experiences_offered']} experiences learned; "
            f"{timing['cpu_ms_per_step']:.2f} ms CPU per step; {summary['wall_s']:.1f} s"
        )
    print(f"wrote {out}/summary.json, learning_curve.png, checkpoint.npz")
    return 0
