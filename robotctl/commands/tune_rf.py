"""``robotctl tune-rf``: tune a task's RF parameters so that random exploration meets rewards and
penalties in the proportions ``--p-plus`` and ``--p-minus`` (seed 000, sec. 3.4).

``--method upa`` drives random actions (the simulator by default, ``--driver URL`` a robot),
from a new start every ``--episode-steps``, and runs UPA (:mod:`robotctl.reward.tuning`) until
it stops; ``--method analytic`` solves the linear case
(:func:`robotctl.reward.tuning.analytic_parameters`). Either way the parameters are then
measured over ``--measure`` further random steps with the parameters fixed. ``--json FILE`` is
also a parameter file for ``robotctl sim --rf-params FILE``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

from robotctl.commands import check_out
from robotctl.common.atomic_files import write_json
from robotctl.errors import ConfigError
from robotctl.loop.rf_tuning import measure, tune_upa
from robotctl.reward.tuning import UPAConfig, analytic_parameters, tuned_parameters
from robotctl.runs.build import build
from robotctl.runs.config import load_config
from robotctl.tasks import RF_TASKS

HELP = ("tune a task's reward-function parameters (analytic or UPA) so that random exploration "
        "gets rewards and penalties in given proportions; writes a JSON parameter file")
EXAMPLE = ("robotctl tune-rf --task obstacle --method upa --p-plus 0.3 --p-minus 0.3 --seed 0 "
           "--json obstacle-rf.json")
_UPA = UPAConfig()


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--task", choices=RF_TASKS, required=True, help="task whose RF to tune")
    p.add_argument("--method", choices=("analytic", "upa"), default="upa",
                   help="analytic (linear estimators only) or upa (default)")
    p.add_argument("--p-plus", type=float, default=_UPA.p_plus,
                   help=f"target proportion of rewards (default {_UPA.p_plus})")
    p.add_argument("--p-minus", type=float, default=_UPA.p_minus,
                   help=f"target proportion of penalties (default {_UPA.p_minus})")
    p.add_argument("--seed", type=int, default=0, help="seed of starts, noise and actions")
    p.add_argument("--config", type=Path, default=None,
                   help="TOML run configuration (its [run] driver and [<task>.reward] RF)")
    p.add_argument("--driver", default=None, help="robot link (default sim://<task>?seed=S)")
    p.add_argument("--iterations", type=int, default=_UPA.max_iterations,
                   help=f"UPA gives up after this many (default {_UPA.max_iterations})")
    p.add_argument("--step", type=float, default=_UPA.step,
                   help=f"UPA's initial parameter step (default {_UPA.step})")
    p.add_argument("--window", type=int, default=_UPA.window,
                   help=f"UPA's observer window, steps (default {_UPA.window})")
    p.add_argument("--check-window", type=int, default=_UPA.check_window,
                   help=f"steps the stop rule counts over (default {_UPA.check_window})")
    p.add_argument("--episode-steps", type=int, default=25,
                   help="random steps from each start before the next (default 25: the "
                   "exploration sees the whole arena, not one corner of it)")
    p.add_argument("--measure", type=int, default=1000,
                   help="random steps to measure the tuned parameters over (default 1000; 0 "
                   "skips it)")
    p.add_argument("--json", type=Path, required=True, help="where to write the result")


def run(args: argparse.Namespace) -> int:
    check_out(args.json, [], "--json")
    if args.measure < 0:
        raise ConfigError(f"--measure: expected an integer >= 0, got {args.measure}")
    try:
        upa_config = UPAConfig(p_plus=args.p_plus, p_minus=args.p_minus, step=args.step,
                               window=args.window, check_window=args.check_window,
                               max_iterations=args.iterations)
    except ConfigError as e:
        raise ConfigError(f"--{str(e).replace('_', '-')}") from None
    config = load_config(args.config)
    try:
        table = dataclasses.replace(getattr(config, args.task),
                                    steps_per_episode=args.episode_steps)
    except ConfigError as e:
        raise ConfigError(f"--episode-steps: {str(e).split(': ', 1)[1]}") from None
    config = dataclasses.replace(config, **{args.task: table})
    spec = dataclasses.replace(config.run, task=args.task, learner="random", seed=args.seed,
                               driver=args.driver or config.run.driver, eval_episodes=0)
    config = dataclasses.replace(config, run=spec)
    t0 = time.monotonic()
    with build(config, source=str(args.config or "defaults")) as r:
        task = r.env.task
        rf = task.rf
        plus, minus = tuned_parameters(rf)
        result = {"task": args.task, "method": args.method, "seed": args.seed,
                  "driver": spec.driver_url, "p_plus": args.p_plus, "p_minus": args.p_minus,
                  "parameter_plus": plus, "parameter_minus": minus}
        if args.method == "analytic":
            rf.set(**analytic_parameters(rf, args.p_plus, args.p_minus))
            result.update(iterations=0, converged=True)
            first = 0
        else:
            upa = tune_upa(r.env, rf, upa_config, seed=args.seed)
            observed_plus, observed_minus = upa.checked()
            result.update(iterations=upa.iterations, converged=upa.converged,
                          observed_plus=observed_plus, observed_minus=observed_minus,
                          trajectory=[dataclasses.asdict(s) for s in upa.trajectory])
            first = r.env.episode + 1
        result.update(theta_plus=rf.parameters[plus], theta_minus=rf.parameters[minus])
        if args.measure:
            m = measure(r.env, steps=args.measure, seed=args.seed, first_episode=first)
            result["measured"] = {"plus": m.plus, "minus": m.minus, "steps": m.steps,
                                  "collisions": m.collisions}
            if args.method == "analytic":
                result.update(observed_plus=m.plus, observed_minus=m.minus)
        result["parameters"] = dict(rf.parameters)
        result["reward"] = dataclasses.asdict(task.reward_config)
    result["wall_s"] = round(time.monotonic() - t0, 3)
    write_json(args.json, result)
    state = "converged" if result["converged"] else "did not converge"
    print(f"{args.method} {state} after {result['iterations']} iterations: {plus} = "
          f"{result['theta_plus']:.4f}, {minus} = {result['theta_minus']:.4f}; observed "
          f"{result.get('observed_plus', float('nan')):.3f} / "
          f"{result.get('observed_minus', float('nan')):.3f}"
          + (f"; measured {result['measured']['plus']:.3f} / {result['measured']['minus']:.3f}"
             f" over {args.measure} steps" if args.measure else "")
          + f"; {result['wall_s']:.1f} s; wrote {args.json}", file=sys.stderr)
    return 0
