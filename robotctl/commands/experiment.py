"""``robotctl experiment``: the seeds' experiments, simulated, one subcommand each.

* ``corridor``: seeds 001/002's alpha study with a supervisor
(:mod:`robotctl.experiments.corridor`);
* ``wall-following``, ``obstacle-avoidance``: the Khepera tasks, arm against arm (the default
  learner, the hand rule, random, seed 000's configuration; :mod:`robotctl.experiments.khepera`):
  a JSON table and a PNG of the Dynamic-UPA observers and theta over time (the first run of each
  arm that has them);
* ``arm-bounds``: seed 000's arm learning to keep off its joint limits with the analytic RF
  parameters (:mod:`robotctl.experiments.arm_bounds`): a JSON and a PNG of the training indicators.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import textwrap
import time
from pathlib import Path

from robotctl.commands import (
    add_executor_arguments,
    check_executor_arguments,
    check_out,
    open_executor_of,
)
from robotctl.common.atomic_files import write_json
from robotctl.errors import ConfigError
from robotctl.experiments.arm_bounds import arm_bounds_runs
from robotctl.experiments.corridor import make_supervisor, study
from robotctl.experiments.khepera import (
    OBSTACLE_ARMS,
    PRESETS,
    WALL_ARMS,
    obstacle_avoidance,
    wall_following,
)
from robotctl.plots import arm_curves, goal_curves, upa_trajectories
from robotctl.runs.config import load_config
from robotctl.sweeps.runner import state_path

HELP = ("reproduce the seeds' experiments in the simulator: the supervised corridor study "
        "(corridor), the Khepera tasks arm against arm (wall-following, obstacle-avoidance) or "
        "seed 000's arm's bound avoidance (arm-bounds)")
EXAMPLE = ("robotctl experiment corridor --alphas 0.1,0.5,0.9 --runs 5 --seed 0 --episodes 15 "
           "--p-supervisor 0.5 --json corridor.json")
WALL_EXAMPLE = "robotctl experiment wall-following --runs 10 --seed 0 --json wall.json"
OBSTACLE_EXAMPLE = ("robotctl experiment obstacle-avoidance --runs 10 --seed 0 "
                    "--json obstacle.json")
ARM_EXAMPLE = "robotctl experiment arm-bounds --seed 0 --json arm.json"
EXPERIMENTS = {"wall-following": wall_following, "obstacle-avoidance": obstacle_avoidance}
"""seed 000's Khepera experiments by subcommand name (``corridor`` is :func:`study`)."""


def add_sweep_arguments(p: argparse.ArgumentParser) -> None:
    """Where the experiment's runs run, and starting over (its state is the JSON's
    ``.state.json``, resumed by the same command)."""
    add_executor_arguments(p)
    p.add_argument("--force", action="store_true",
                   help="start over, discarding the saved runs of an interrupted sweep "
                   "(the JSON's name with .state.json)")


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
    p.description = (
        f"{textwrap.fill(HELP[0].upper() + HELP[1:] + '.', 88)}\n\n'corridor' runs tabular Q "
        "with a supervisor for several learning rates, and the\nsupervisor-only baseline, in "
        "the simulated corridor; 'wall-following' and 'obstacle-avoidance'\ncompare the default "
        "learner with a hand-written rule, random moves and seed 000's\nconfiguration on the "
        "simulated Khepera; 'arm-bounds' trains a two-joint arm to keep\noff its joint limits. See "
        "'robotctl experiment corridor --help' etc."
    )
    p.epilog = (f"examples:\n  {EXAMPLE}\n  {WALL_EXAMPLE}\n  {OBSTACLE_EXAMPLE}\n"
                f"  {ARM_EXAMPLE}")
    sub = p.add_subparsers(dest="study", required=True, metavar="EXPERIMENT")
    c = sub.add_parser(
        "corridor",
        help="seeds 001/002's corridor study: tabular Q with a supervisor, per learning rate",
        description=(
            "Seeds 001/002's corridor study: tabular Q with a supervisor for several learning\n"
            "rates, and the supervisor-only baseline, in the simulated corridor; a JSON of the\n"
            "conditions and a table on stdout."
        ),
        epilog=f"example: {EXAMPLE}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    c.add_argument("--alphas", default="0.1,0.5,0.9", help="learning rates, comma-separated")
    c.add_argument("--runs", "--trials", dest="trials", type=int, default=5,
                   help="trials per condition, as every experiment's --runs (default 5)")
    c.add_argument("--seed", type=int, default=0,
                   help="seed of the first trial; trial k: seed + k (default 0)")
    c.add_argument("--episodes", type=int, default=15, help="episodes per trial")
    c.add_argument("--obstacles", action="store_true",
                   help="the robustness course (a trashcan and a chair in the corridors)")
    c.add_argument("--p-supervisor", default="0.5",
                   help="share of the supervisor's actions; comma-separated to compare, e.g. 0.5,0")
    c.add_argument("--supervisor", type=Path, default=None, metavar="FILE",
                   help="supervisor table from robotctl teleop --record (default: the fill plus "
                   "a scripted drive of the simulated route)")
    c.add_argument("--config", type=Path, default=None,
                   help="TOML file of run parameters ([corridor], [tabular], [explore])")
    c.add_argument("--json", type=Path, required=True, metavar="FILE", help="results file")
    c.add_argument("--plot", type=Path, default=None, metavar="PNG",
                   help="also draw each condition's share of goal episodes per episode")
    add_sweep_arguments(c)
    c.set_defaults(_experiment=_corridor)
    for name, example, arms, seed000 in (
        ("wall-following", WALL_EXAMPLE, WALL_ARMS, "plain Q-learning vs Dynamic-UPA"),
        ("obstacle-avoidance", OBSTACLE_EXAMPLE, OBSTACLE_ARMS,
         "the integral vs the maximum IR estimator"),
    ):
        task = "wall" if name == "wall-following" else "obstacle"
        k = sub.add_parser(
            name,
            help=f"the Khepera's {name}, arm against arm: the default learner, the hand rule, "
            "seed 000's configuration",
            description=textwrap.fill(
                f"The simulated Khepera's {name}, arm against arm over seeds S..S+N-1: "
                f"{', '.join(arms)} (seed 000's: {seed000}). Writes one JSON object per arm "
                "(the hand rule's always) "
                "and a PNG of the Dynamic-UPA observers and theta over time (the first run of "
                "each arm that has them).", 88),
            epilog=f"example: {example}",
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        k.add_argument("--runs", type=int, default=10, help="runs per arm (default 10)")
        k.add_argument("--seed", type=int, default=0,
                       help="seed of the first run; run k: seed + k")
        k.add_argument("--arms", default=None, metavar="A,B,...",
                       help=f"arms to run, of {','.join(arms)} (default: the preset's: "
                       f"{','.join(PRESETS['default'][task])}; hand_rule always)")
        k.add_argument("--preset", choices=tuple(PRESETS), default="default",
                       help="default arms: 'default', or 'seed000' (seed 000's RFs, RBF network "
                       f"and Dynamic-UPA comparison: {','.join(PRESETS['seed000'][task])})")
        k.add_argument("--episodes", type=int, default=None,
                       help="training episodes of 200 moves of every learning arm (default: "
                       "each arm's own: learned 20 for obstacle, 60 for wall; seed 000's 10)")
        k.add_argument("--json", type=Path, required=True, help="where to write the table")
        k.add_argument("--plot", type=Path, default=None,
                       help="PNG of observers and theta (default: the JSON's name with .png)")
        k.add_argument("--out", type=Path, default=None,
                       help="folder to keep every run's run directory in (default: none kept)")
        k.add_argument("--reflexes", action="store_true",
                       help="train seed 000's RBF arms with its learning reflexes (default off)")
        if task == "obstacle":
            k.add_argument("--no-curve", dest="curve", action="store_false",
                           help="skip the learning curves (a greedy test after 250, 500, 1000, "
                           "... training moves)")
        else:
            k.add_argument("--curve", action="store_true",
                           help="also test each learning arm after 250, 500, 1000, ... moves")
        add_sweep_arguments(k)
        if name == "wall-following":
            k.add_argument("--targets", default="0.4,0.2", metavar="P_PLUS,P_MINUS",
                           help="Dynamic-UPA's target proportions of rewards and penalties "
                           "(default 0.4,0.2; the seed's second group: 0.3,0.3)")
            k.add_argument("--theta", default=None, metavar="THETA_PLUS,THETA_MINUS",
                           help="the plain and dynamic_upa arms' initial RF parameters "
                           "(default the seed's 0.3,0.05)")
        k.set_defaults(_experiment=_khepera, _arms=arms)
    m = sub.add_parser(
        "arm-bounds",
        help="seed 000's arm: learning to keep off the joint limits with the analytic RF",
        description=(
            "Seed 000's bound-avoidance experiment (sec. 4.3) on a simulated two-joint arm:\n"
            "the RF's parameters by the analytic method (hot region a = 0.3 rad, p+ = p- =\n"
            "1/3: theta- = 0.1, theta+ = 0.2 rad), the growing RBF Q-learner trained with\n"
            "them (exploration noise falling linearly to none), then a greedy test against\n"
            "random actions from the same starts: overbounds (moves stopped at a joint limit)\n"
            "and the share of moves ending in the hot region. Writes a JSON and a PNG of the\n"
            "training indicators (overbounds per iteration, average distance to the limits,\n"
            "sum of reinforcements, hidden units)."
        ),
        epilog=f"example: {ARM_EXAMPLE}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    m.add_argument("--seed", type=int, default=0,
                   help="random seed (default 0); with --runs, of the first run")
    m.add_argument("--runs", type=int, default=1,
                   help="runs, with seeds --seed, --seed + 1, ... (default 1); the JSON and "
                   "plot are the first's, with every run's test figures under \"runs\"")
    m.add_argument("--moves", type=int, default=2000,
                   help="training moves, in trials of 100 from random starts (default 2000)")
    m.add_argument("--test-moves", type=int, default=1000,
                   help="greedy test moves, and as many random ones (default 1000)")
    m.add_argument("--json", type=Path, required=True, metavar="FILE", help="results file")
    m.add_argument("--plot", type=Path, default=None, metavar="PNG",
                   help="PNG of the training indicators (default: the JSON's name with .png)")
    add_sweep_arguments(m)
    m.set_defaults(_experiment=_arm)


def run(args: argparse.Namespace) -> int:
    return args._experiment(args)


def _corridor(args: argparse.Namespace) -> int:
    alphas = _numbers(args.alphas, "--alphas", 1e-9, 1.0)
    shares = _numbers(args.p_supervisor, "--p-supervisor", 0.0, 1.0)
    if args.trials < 1 or args.episodes < 1:
        raise ConfigError("--runs and --episodes: expected integers >= 1")
    if args.seed < 0:
        raise ConfigError(f"--seed: expected an integer >= 0, got {args.seed}")
    inputs = [p for p in (args.supervisor, args.config) if p]
    check_out(args.json, inputs, "--json")
    check_executor_arguments(args)
    state = state_path(args.json)
    check_out(state, [*inputs, args.json], "--json")
    if args.plot is not None:
        check_out(args.plot, [*inputs, args.json], "--plot")
    base = load_config(args.config)
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="robotctl-supervisor-") as tmp:
        supervisor = args.supervisor
        if supervisor is None:
            supervisor = Path(tmp) / "supervisor.json"
            outcome = make_supervisor(base, supervisor)
            print(f"supervisor: systematic fill + the scripted route ({outcome or 'no goal'})",
                  file=sys.stderr)
        with open_executor_of(args) as executor:
            results = study(base, alphas=alphas, trials=args.trials, seed=args.seed,
                            episodes=args.episodes,
                            obstacles=args.obstacles, p_supervisors=shares,
                            supervisor=supervisor, executor=executor, state=state,
                            force=args.force)
    results["wall_s"] = round(time.monotonic() - t0, 1)
    args.json.write_text(json.dumps(results, indent=1) + "\n")
    if args.plot is not None:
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


def _khepera(args: argparse.Namespace) -> int:
    plot = args.plot or args.json.with_suffix(".png")
    check_out(args.json, [], "--json")
    check_out(plot, [args.json], "--plot")
    for flag, value in (("--runs", args.runs), ("--episodes", args.episodes)):
        if value is not None and value < 1:
            raise ConfigError(f"{flag}: expected an integer >= 1, got {value}")
    if args.seed < 0:
        raise ConfigError(f"--seed: expected an integer >= 0, got {args.seed}")
    extra: dict = {"curve": args.curve, "episodes": args.episodes}
    if args.arms is not None:
        arms = [a.strip() for a in args.arms.split(",")]
        unknown = [a for a in arms if a not in args._arms]
        if unknown or not arms:
            raise ConfigError(f"--arms: expected arms of {','.join(args._arms)}, got "
                              f"{args.arms!r}")
        extra["arms"] = list(dict.fromkeys(arms))
    if args.study == "wall-following":
        targets = _numbers(args.targets, "--targets", 0.0, 1.0)
        if len(targets) != 2:
            raise ConfigError(f"--targets: expected two numbers P_PLUS,P_MINUS, got "
                              f"{args.targets!r}")
        extra["targets"] = tuple(targets)
        if args.theta is not None:
            theta = _numbers(args.theta, "--theta", 0.0, 1.0)
            if len(theta) != 2:
                raise ConfigError(f"--theta: expected two numbers THETA_PLUS,THETA_MINUS, got "
                                  f"{args.theta!r}")
            extra["theta"] = tuple(theta)
    check_executor_arguments(args)
    state = state_path(args.json)
    check_out(state, [args.json], "--json")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    with open_executor_of(args) as executor:
        result = EXPERIMENTS[args.study](runs=args.runs, seed=args.seed, preset=args.preset,
                                         out=args.out, reflexes=args.reflexes,
                                         executor=executor, state=state, force=args.force,
                                         **extra)
    result["wall_s"] = round(time.monotonic() - t0, 1)
    write_json(args.json, result)
    firsts = {}
    for arm, table in result.items():
        rows = table.get("details", []) if isinstance(table, dict) else []
        if rows and rows[0].get("dynamic_upa"):
            firsts[arm] = rows[0]["dynamic_upa"]
    if firsts:
        upa_trajectories(firsts, plot, title=f"{args.study}: Dynamic-UPA, seed {args.seed}")
    for arm, v in result.items():
        if not isinstance(v, dict) or "runs" not in v:
            continue
        line = (f"{v['acceptable']}/{v['runs']} acceptable, contacts {v['test_collisions']}"
                if "acceptable" in v else f"contacts {v['test_collisions']}")
        metres = sum(v["distance_m"]) / len(v["distance_m"])
        print(f"{args.study} {arm}: {line}; mean distance {metres:.1f} m", file=sys.stderr)
    print(f"{args.study}: {result['wall_s']} s; wrote {args.json}"
          + (f", {plot}" if firsts else ""), file=sys.stderr)
    return 0


def _arm(args: argparse.Namespace) -> int:
    plot = args.plot or args.json.with_suffix(".png")
    check_out(args.json, [], "--json")
    check_out(plot, [args.json], "--plot")
    for flag, value, low in (("--seed", args.seed, 0), ("--moves", args.moves, 1),
                             ("--test-moves", args.test_moves, 1), ("--runs", args.runs, 1)):
        if value < low:
            raise ConfigError(f"{flag}: expected an integer >= {low}, got {value}")
    check_executor_arguments(args)
    state = state_path(args.json)
    check_out(state, [args.json], "--json")
    t0 = time.monotonic()
    with open_executor_of(args) as executor:
        result = arm_bounds_runs(runs=args.runs, seed=args.seed, moves=args.moves,
                                 test_moves=args.test_moves, executor=executor, state=state,
                                 force=args.force)
    result["wall_s"] = round(time.monotonic() - t0, 1)
    write_json(args.json, result)
    arm_curves(result, plot, title=f"arm bound avoidance, seed {args.seed} (theta+ = "
                                   f"{result['theta_plus']:.2f}, theta- = "
                                   f"{result['theta_minus']:.2f} rad)")
    test, base, train = result["test"], result["baseline"], result["training"]
    print(f"arm-bounds seed {args.seed}: greedy test {test['overbounds']} overbounds in "
          f"{test['moves']} moves ({test['hot_region_fraction']:.1%} in the hot region), "
          f"random {base['overbounds']} ({base['hot_region_fraction']:.1%}); training "
          f"{train['overbounds']} in {train['moves']}, {train['units']} units; "
          f"{result['wall_s']} s; wrote {args.json}, {plot}", file=sys.stderr)
    if args.runs > 1:
        print("arm-bounds greedy test overbounds per seed: " + ", ".join(
            f"{r['seed']}: {r['test']['overbounds']}" for r in result["runs"]), file=sys.stderr)
    return 0
