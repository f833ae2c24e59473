"""``robotctl plot``: PNG plots of a learned Q surface or of run summaries."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from robotctl.errors import ConfigError
from robotctl.learners import load_checkpoint
from robotctl.plots import learning_curve, value_surface

HELP = "plot a learned Q surface over the 2-D action space (value) or learning curves (curve)"
EXAMPLE = "robotctl plot value --checkpoint runs/demo/checkpoint.npz --state 0.3,0.6 --out q.png"


def _state(text: str) -> np.ndarray:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers like 0.3,0.6, got {text!r}") from None
    return np.array(values)


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="what", required=True, metavar="WHAT")
    v = sub.add_parser(
        "value",
        help="Q(state, action) over the action square (the seed's Fig. 20)",
        epilog=f"example: {EXAMPLE}",
    )
    v.add_argument("--checkpoint", type=Path, required=True, help="learner checkpoint (.npz)")
    v.add_argument("--state", type=_state, required=True, help="state, e.g. 0.3,0.6")
    v.add_argument("--out", type=Path, default=Path("value.png"), help="PNG to write")
    v.add_argument("--resolution", type=int, default=81, help="grid points per axis (default 81)")
    c = sub.add_parser(
        "curve",
        help="final distance per episode of one or more runs",
        epilog="example: robotctl plot curve runs/a/summary.json runs/b/summary.json"
        " --out curves.png",
    )
    c.add_argument("summaries", type=Path, nargs="+", help="summary.json files")
    c.add_argument("--out", type=Path, default=Path("curves.png"), help="PNG to write")


def run(args: argparse.Namespace) -> int:
    if args.what == "value":
        learner = load_checkpoint(args.checkpoint)
        policy = learner.snapshot()
        dim = getattr(learner, "state_dim", len(args.state))
        if len(args.state) != dim:
            raise ConfigError(f"--state: expected {dim} values, got {len(args.state)}")
        if args.resolution < 2:
            raise ConfigError(f"--resolution must be at least 2, got {args.resolution}")
        value_surface(
            policy,
            args.state,
            args.out,
            resolution=args.resolution,
            title=f"{learner.kind}: Q at state ({', '.join(f'{x:.2f}' for x in args.state)})",
        )
    else:
        summaries = {}
        for path in args.summaries:
            try:
                s = json.loads(path.read_text())
                summaries[f"{s['learner']} seed {s['seed']} ({path.parent.name})"] = s
            except (OSError, ValueError, KeyError) as e:
                raise ConfigError(f"{path}: not a readable summary.json ({e})") from e
        learning_curve(summaries, args.out)
    print(f"wrote {args.out}")
    return 0
