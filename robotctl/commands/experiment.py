"""``robotctl experiment corridor``: seeds 001/002's alpha study with a supervisor, simulated."""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from robotctl.commands import check_out
from robotctl.config import load_config
from robotctl.errors import ConfigError
from robotctl.experiment import make_supervisor, study

HELP = ("seeds 001/002's corridor study: tabular Q with a supervisor for several learning "
        "rates, and the supervisor-only baseline, in the simulated corridor")
EXAMPLE = ("robotctl experiment corridor --alphas 0.1,0.5,0.9 --trials 5 --episodes 15 "
           "--p-supervisor 0.5 --json corridor.json")


def _numbers(text: str, option: str, lo: float, hi: float) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise ConfigError(f"{option}: expected comma-separated numbers, got {text!r}") from None
    bad = [v for v in values if not lo <= v <= hi]
    if bad or not values:
        raise ConfigError(f"{option}: expected numbers in [{lo:g}, {hi:g}], got {text!r}")
    return values


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("study", choices=("corridor",), help="the experiment (corridor)")
    p.add_argument("--alphas", default="0.1,0.5,0.9", help="learning rates, comma-separated")
    p.add_argument("--trials", type=int, default=5, help="trials per condition (seeds 0..N-1)")
    p.add_argument("--episodes", type=int, default=15, help="episodes per trial")
    p.add_argument("--obstacles", action="store_true",
                   help="the robustness course (a trashcan and a chair in the corridors)")
    p.add_argument("--p-supervisor", default="0.5",
                   help="share of the supervisor's actions; comma-separated to compare, e.g. 0.5,0")
    p.add_argument("--supervisor", type=Path, default=None, metavar="FILE",
                   help="supervisor table from robotctl teleop --record (default: the fill plus "
                   "a scripted drive of the simulated route)")
    p.add_argument("--config", type=Path, default=None,
                   help="TOML file of run parameters ([corridor], [tabular], [explore])")
    p.add_argument("--json", type=Path, required=True, metavar="FILE", help="results file")
    p.add_argument("--plot", type=Path, default=None, metavar="PNG",
                   help="also draw each condition's share of goal episodes per episode")


def run(args: argparse.Namespace) -> int:
    alphas = _numbers(args.alphas, "--alphas", 1e-9, 1.0)
    shares = _numbers(args.p_supervisor, "--p-supervisor", 0.0, 1.0)
    if args.trials < 1 or args.episodes < 1:
        raise ConfigError("--trials and --episodes: expected integers >= 1")
    inputs = [p for p in (args.supervisor, args.config) if p]
    check_out(args.json, inputs, "--json")
    if args.plot is not None:
        check_out(args.plot, [*inputs, args.json], "--plot")
    base = load_config(args.config)
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="robotctl-supervisor-") as tmp:
        supervisor = args.supervisor
        if supervisor is None:
            from sim_backend.corridor import CORRIDOR_ROUTE

            supervisor = Path(tmp) / "supervisor.json"
            outcome = make_supervisor(base, CORRIDOR_ROUTE, supervisor)
            print(f"supervisor: systematic fill + the scripted route ({outcome or 'no goal'})",
                  file=sys.stderr)
        results = study(base, alphas=alphas, trials=args.trials, episodes=args.episodes,
                        obstacles=args.obstacles, p_supervisors=shares, supervisor=supervisor,
                        progress=lambda line: print(line, file=sys.stderr, flush=True))
    results["wall_s"] = round(time.monotonic() - t0, 1)
    args.json.write_text(json.dumps(results, indent=1) + "\n")
    if args.plot is not None:
        from robotctl.plots import goal_curves

        goal_curves(results, args.plot, title="corridor" + (" with obstacles" * args.obstacles))
    b = results["baseline"]
    print(f"{'condition':<28} {'fastest s':>9} {'mean s':>8} {'sd s':>7} {'goal n':>7} "
          f"{'return':>8} {'match':>6}")
    print(f"{'supervisor baseline':<28} {_f(b['fastest_s'])} {_f(b['time_s'], 8)} {'-':>7} "
          f"{b['goal_trials']:>3}/{b['trials']:<3} {_f(b['return'], 8)} {'-':>6}")
    for c in results["conditions"]:
        name = f"p_sup {c['p_supervisor']:g} alpha {c['alpha']:g}"
        print(f"{name:<28} {_f(c['fastest_s'])} {_f(c['mean_s'], 8)} {_f(c['sd_s'], 7)} "
              f"{c['goal_episodes']:>3}/{c['episodes']:<3} {_f(c['mean_return'], 8)} "
              f"{_f(c['supervisor_match'], 6, 2)}")
    print(f"wrote {args.json} ({results['wall_s']:.0f} s)")
    return 0


def _f(value: float | None, width: int = 9, digits: int = 1) -> str:
    return f"{value:>{width}.{digits}f}" if value is not None else f"{'-':>{width}}"
