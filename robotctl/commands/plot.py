"""``robotctl plot``: PNG plots of a learned Q surface or of run summaries."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from robotctl.commands import check_out
from robotctl.errors import ConfigError
from robotctl.learners import load_checkpoint
from robotctl.plots import error_curves, headline, learning_curve, value_surface
from robotctl.tasks import RF_TASKS

HELP = ("plot a learned Q surface over the 2-D action space (value), learning curves (curve) or "
        "parameter-test error curves (errors)")
EXAMPLE = "robotctl plot value --checkpoint runs/demo/checkpoint.npz --state 0.3,0.6 --out q.png"
CURVE_EXAMPLE = "robotctl plot curve runs/a/summary.json runs/b/summary.json --out curves.png"
ERRORS_EXAMPLE = "robotctl plot errors wirefit.json raster.json --out fig22.png"

#: Grid points per axis of ``plot value``: the grid is resolution**2 Q evaluations.
RESOLUTION_RANGE = (2, 1001)


def _state(text: str) -> np.ndarray:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers like 0.3,0.6, got {text!r}") from None
    return np.array(values)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = (
        f"{HELP}.\n\n'value' draws Q(state, action) of a learner checkpoint at one state; "
        "'curve' draws the\nfinal distance (or return) and exploration probability per episode "
        "of runs\n(their summary.json).\n"
        "See 'robotctl plot value --help' and 'robotctl plot curve --help'."
    )
    p.epilog = f"examples:\n  {EXAMPLE}\n  {CURVE_EXAMPLE}\n  {ERRORS_EXAMPLE}"
    sub = p.add_subparsers(dest="what", required=True, metavar="WHAT")
    v = sub.add_parser(
        "value",
        help="Q(state, action) over the action square (the seed's Fig. 20)",
        description=(
            "Draw Q(state, action) of a learner checkpoint over the action square [-1, 1]^2\n"
            "(left, right wheel) at one state, with the greedy action and, for wire fitting,\n"
            "the wires, as a PNG."
        ),
        epilog=f"example: {EXAMPLE}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    v.add_argument("--checkpoint", type=Path, required=True, help="learner checkpoint (.npz)")
    v.add_argument("--state", type=_state, required=True,
                   help="state, values in [0, 1], e.g. 0.3,0.6")
    v.add_argument("--out", type=Path, default=Path("value.png"),
                   help="PNG to write; its folder must exist (default value.png)")
    lo, hi = RESOLUTION_RANGE
    v.add_argument("--resolution", type=int, default=81,
                   help=f"grid points per axis, {lo} to {hi} (default 81)")
    c = sub.add_parser(
        "curve",
        help="final distance per episode of one or more runs",
        description=(
            "Draw the final distance per episode (top) and the probability of an exploratory\n"
            "action (bottom) of one or more runs, one line per summary.json, as a PNG.\n"
            "Episodes whose final distance is null (they started lost) are gaps. Runs of the\n"
            "tasks without a distance (obstacle, wall) draw their return per episode instead,\n"
            "the sum of their rewards."
        ),
        epilog=f"example: {CURVE_EXAMPLE}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    c.add_argument("summaries", type=Path, nargs="+", help="summary.json files")
    c.add_argument("--out", type=Path, default=Path("curves.png"),
                   help="PNG to write; its folder must exist (default curves.png)")
    e = sub.add_parser(
        "errors",
        help="error curves of robotctl evaluate results, side by side (the seed's Fig. 22)",
        description=(
            "Draw the test error after each training sample of one or more robotctl evaluate\n"
            "results (their JSON), with the spread across repeats and each guessing line."
        ),
        epilog=f"example: {ERRORS_EXAMPLE}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    e.add_argument("results", type=Path, nargs="+", help="robotctl evaluate JSON files")
    e.add_argument("--out", type=Path, default=Path("errors.png"),
                   help="PNG to write; its folder must exist (default errors.png)")


def _number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def read_summary(path: Path) -> dict:
    """The run summary in ``path``, checked to be one ``plot curve`` can draw.

    A summary is ``{"task", "learner", "seed", "episodes": [{"index", "final_distance", ...}]}``
    with at least one episode; ``final_distance`` is a number or null (an episode that started
    lost). An RF task's episodes (:data:`~robotctl.tasks.RF_TASKS`) are drawn by their
    ``return``, which must be a number.

    Raises:
        ConfigError: unreadable, not JSON, or not such a summary (the message names ``path`` and
            what is missing).
    """
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ConfigError(f"{path}: not a readable summary.json ({e})") from e
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: not a run summary: expected a JSON object, got a "
                          f"{type(data).__name__}")
    missing = [k for k in ("task", "learner", "seed", "episodes") if k not in data]
    if missing:
        raise ConfigError(f"{path}: not a run summary: no {', '.join(map(repr, missing))}")
    episodes = data["episodes"]
    if not isinstance(episodes, list):
        raise ConfigError(f"{path}: 'episodes' is not a list")
    if not episodes:
        raise ConfigError(f"{path}: no episodes to plot")
    for i, e in enumerate(episodes):
        if not isinstance(e, dict):
            raise ConfigError(f"{path}: episode {i} is not an object")
        for key in ("index", "final_distance"):
            if key not in e:
                raise ConfigError(f"{path}: episode {i} has no {key!r}")
        if not (isinstance(e["index"], int) and not isinstance(e["index"], bool)):
            raise ConfigError(f"{path}: episode {i}: 'index' is not an integer: {e['index']!r}")
        if e["final_distance"] is not None and not _number(e["final_distance"]):
            raise ConfigError(f"{path}: episode {i}: 'final_distance' is not a number or null: "
                              f"{e['final_distance']!r}")
        if data["task"] in RF_TASKS and not _number(e.get("return")):
            raise ConfigError(f"{path}: episode {i}: 'return' is not a number: "
                              f"{e.get('return')!r}")
        if e.get("explore_p") is not None and not _number(e["explore_p"]):
            raise ConfigError(f"{path}: episode {i}: 'explore_p' is not a number: "
                              f"{e['explore_p']!r}")
    return data


def _value(args: argparse.Namespace) -> None:
    lo, hi = RESOLUTION_RANGE
    if not lo <= args.resolution <= hi:
        raise ConfigError(f"--resolution: expected {lo} to {hi} grid points, got {args.resolution}")
    state = args.state
    if not all(math.isfinite(x) and 0.0 <= x <= 1.0 for x in state):
        text = ",".join(f"{x:g}" for x in state)
        raise ConfigError(f"--state {text}: expected finite values in [0, 1]")
    learner = load_checkpoint(args.checkpoint)
    dim = getattr(learner, "state_dim", len(state))
    if len(state) != dim:
        raise ConfigError(f"--state: expected {dim} values, got {len(state)}")
    if getattr(learner, "action_dim", 2) != 2:
        raise ConfigError(f"{args.checkpoint}: the value plot needs 2 actions (left, right "
                          f"wheel), the learner has {learner.action_dim}")
    value_surface(
        learner.snapshot(),
        state,
        args.out,
        resolution=args.resolution,
        title=f"{learner.kind}: Q at state ({', '.join(f'{x:.2f}' for x in state)})",
    )


def _curve(args: argparse.Namespace) -> None:
    summaries: dict[str, dict] = {}
    for path in args.summaries:
        s = read_summary(path)
        label = f"{s['learner']} seed {s['seed']} ({path.resolve().parent.name})"
        summaries[label if label not in summaries else str(path)] = s
    if headline(summaries) == "final_distance" and all(
            e["final_distance"] is None for s in summaries.values() for e in s["episodes"]):
        raise ConfigError(
            f"{', '.join(map(str, args.summaries))}: every final_distance is null (every "
            "episode started lost): nothing to plot"
        )
    learning_curve(summaries, args.out)


def _errors(args: argparse.Namespace) -> None:
    results: dict[str, dict] = {}
    for path in args.results:
        try:
            r = json.loads(path.read_text())
            keys = ("learner", "samples", "curve_mean", "curve_var", "guess_error",
                    "crossing_sample")
            missing = [k for k in keys if k not in r]
        except (OSError, ValueError, TypeError) as e:
            raise ConfigError(f"{path}: not a readable robotctl evaluate result ({e})") from e
        if missing:
            raise ConfigError(f"{path}: not a robotctl evaluate result: no {missing[0]!r}")
        label = r["learner"] if r["learner"] not in results else f"{r['learner']} ({path.name})"
        results[label] = r
    error_curves(results, args.out, title="parameter test: test error per training sample")


def run(args: argparse.Namespace) -> int:
    inputs = {"value": lambda: [args.checkpoint], "curve": lambda: args.summaries,
              "errors": lambda: args.results}[args.what]()
    check_out(args.out, inputs)
    {"value": _value, "curve": _curve, "errors": _errors}[args.what](args)
    print(f"wrote {args.out}")
    return 0
