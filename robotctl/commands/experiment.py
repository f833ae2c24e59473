"""``robotctl experiment``: seed 000's Khepera comparisons in the simulator
(:mod:`robotctl.reward.experiments`): a JSON table and a PNG of the Dynamic-UPA observers and
theta over time (the first run of each variant that has them)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from robotctl.checkpoint import write_json
from robotctl.commands import check_out
from robotctl.errors import ConfigError
from robotctl.plots import upa_trajectories
from robotctl.reward.experiments import obstacle_avoidance, wall_following

HELP = ("reproduce seed 000's Khepera experiments: wall following (plain Q-learning vs "
        "Dynamic-UPA) or obstacle avoidance (integral vs maximum estimator)")
EXAMPLE = "robotctl experiment wall-following --runs 10 --seed 0 --json wall.json"
EXPERIMENTS = {"wall-following": wall_following, "obstacle-avoidance": obstacle_avoidance}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", choices=tuple(EXPERIMENTS), help="which experiment")
    p.add_argument("--runs", type=int, default=5, help="runs per variant (default 5)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first run; run k: seed + k")
    p.add_argument("--episodes", type=int, default=10,
                   help="training episodes of 200 moves per run (default 10: 2000 iterations)")
    p.add_argument("--json", type=Path, required=True, help="where to write the table")
    p.add_argument("--plot", type=Path, default=None,
                   help="PNG of observers and theta (default: the JSON's name with .png)")
    p.add_argument("--out", type=Path, default=None,
                   help="folder to keep every run's run directory in (default: none kept)")


def run(args: argparse.Namespace) -> int:
    plot = args.plot or args.json.with_suffix(".png")
    check_out(args.json, [], "--json")
    check_out(plot, [args.json], "--plot")
    for flag, value in (("--runs", args.runs), ("--episodes", args.episodes)):
        if value < 1:
            raise ConfigError(f"{flag}: expected an integer >= 1, got {value}")
    if args.seed < 0:
        raise ConfigError(f"--seed: expected an integer >= 0, got {args.seed}")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    result = EXPERIMENTS[args.name](runs=args.runs, seed=args.seed, episodes=args.episodes,
                                    out=args.out,
                                    progress=lambda line: print(line, file=sys.stderr,
                                                                flush=True))
    result["wall_s"] = round(time.monotonic() - t0, 1)
    write_json(args.json, result)
    firsts = {}
    for variant, table in result.items():
        rows = table.get("details", []) if isinstance(table, dict) else []
        if rows and rows[0].get("dynamic_upa"):
            firsts[variant] = rows[0]["dynamic_upa"]
    if firsts:
        upa_trajectories(firsts, plot, title=f"{args.name}: Dynamic-UPA, seed {args.seed}")
    summary = {k: (v["test_collisions"] if "test_collisions" in v else
                   f"{v['acceptable']}/{v['runs']} acceptable")
               for k, v in result.items() if isinstance(v, dict)}
    print(f"{args.name}: {summary}; {result['wall_s']} s; wrote {args.json}"
          + (f", {plot}" if firsts else ""), file=sys.stderr)
    return 0
