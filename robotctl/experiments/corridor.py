"""Seeds 001/002's alpha study in the simulated corridor (``robotctl experiment corridor``).

Per condition (alpha, environment, p_supervisor): ``trials`` runs of ``episodes`` episodes
through :func:`robotctl.runs.build.build`, the tabular learner with the supervisor, Q carried over
between a trial's episodes; trial ``k`` has seed ``seed + k`` (``--seed``, default 0). The
supervisor-only baseline is one episode per trial with ``p_supervisor = 1``. Times are the
simulated time from the start to the terminal state, s. A condition's ``supervisor_match`` is
the fraction, averaged over trials, of the trial's frequently visited states (visited at least
``FREQUENT_VISITS`` times) where the final greedy policy agrees with the supervisor table.

The supervisor table is the systematic fill plus one remote-controlled run: a file from
``robotctl teleop --record``, or by default :func:`record_route` driving
:data:`sim_backend.corridor.CORRIDOR_ROUTE`'s moves in the obstacle-free course.
"""

from __future__ import annotations

import dataclasses
import hashlib
import statistics
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

from robotctl.loop.controller import StepRecord
from robotctl.loop.env import RobotEnv
from robotctl.runs.build import build, build_env
from robotctl.runs.config import RunConfig
from robotctl.supervised.actions import ACTIONS, action_vector
from robotctl.supervised.supervisor import SupervisorTable
from robotctl.sweeps.executors import Executor, LocalExecutor
from robotctl.sweeps.runner import Job, run_jobs
from sim_backend.corridor import CORRIDOR_ROUTE

FREQUENT_VISITS = 10
"""Visits over a trial that make a state "frequently visited"."""


def record_route(env: RobotEnv, route: Sequence[str], table: SupervisorTable) -> str:
    """Drive ``route`` (action names) from an episode start, recording each (state, action)
    into ``table``; returns the outcome ("" if the route ends before a terminal state)."""
    state, _ = env.reset()
    for name in route:
        code = ACTIONS.index(name)
        table.record(int(state[0]), code)
        state, _, terminated, _, info = env.step(action_vector(code))
        if terminated:
            return info["outcome"]
    return ""


def corridor_config(base: RunConfig, *, alpha: float, obstacles: bool, p_supervisor: float,
                    supervisor: Path, episodes: int, seed: int) -> RunConfig:
    """``base`` set up for one trial of the study: the seeds' linear epsilon, 0.9 (1 - e / N)
    in episode e of N (0.90, 0.84, ..., 0.06 for 15)."""
    scenario = "corridor-obstacles" if obstacles else "corridor"
    return dataclasses.replace(
        base,
        run=dataclasses.replace(base.run, task="corridor", learner="tabular", episodes=episodes,
                                eval_episodes=0, seed=seed, clock="lockstep",
                                driver=f"sim://{scenario}?seed={seed}"),
        tabular=dataclasses.replace(base.tabular, alpha=alpha),
        explore=dataclasses.replace(base.explore, mode="supervised", p_supervisor=p_supervisor,
                                    supervisor=str(supervisor), epsilon=0.9,
                                    epsilon_min=0.9 / episodes,
                                    decay_episodes=max(1, episodes - 1)),
    )


def run_trial(config: RunConfig) -> dict:
    """One trial: per-episode outcome, steps, return and time, and the policy's match."""
    visits: Counter[int] = Counter()
    elapsed: list[float] = []

    def hook(r: StepRecord) -> None:
        visits[int(r.experience.state[0])] += 1
        if r.experience.done or r.info["outcome"]:
            elapsed.append(r.info["elapsed_s"])

    with build(config) as run:
        run.controller.hooks.append(hook)
        summary = run.execute()
        policy = run.learner.snapshot()
        table = SupervisorTable.load(Path(config.explore.supervisor), run.env.task.deds)
    frequent = [s for s, n in visits.items() if n >= FREQUENT_VISITS]
    match = (sum(policy.greedy_code(s) == table.actions[s] for s in frequent) / len(frequent)
             if frequent else None)
    episodes = summary["episodes"]
    times = iter(elapsed)
    return {
        "episodes": [{"outcome": e["outcome"], "steps": e["steps"], "return": e["return"],
                      "time_s": next(times) if e["outcome"] in ("goal", "fail") else None}
                     for e in episodes],
        "supervisor_match": match, "frequent_states": len(frequent),
    }


def condition(trials: list[dict], **keys: object) -> dict:
    """A condition's row of the table from its trials."""
    episodes = [e for t in trials for e in t["episodes"]]
    goal_times = [e["time_s"] for e in episodes if e["outcome"] == "goal"]
    matches = [t["supervisor_match"] for t in trials if t["supervisor_match"] is not None]
    return {
        **keys,
        "trials": len(trials),
        "episodes": len(episodes),
        "goal_episodes": len(goal_times),
        "fail_episodes": sum(e["outcome"] == "fail" for e in episodes),
        "fastest_s": min(goal_times) if goal_times else None,
        "mean_s": statistics.fmean(goal_times) if goal_times else None,
        "sd_s": statistics.stdev(goal_times) if len(goal_times) > 1 else None,
        "mean_return": statistics.fmean(e["return"] for e in episodes),
        "supervisor_match": statistics.fmean(matches) if matches else None,
        "per_trial": trials,
    }


def study(
    base: RunConfig,
    *,
    alphas: Sequence[float],
    trials: int,
    episodes: int,
    obstacles: bool,
    seed: int = 0,
    p_supervisors: Sequence[float],
    supervisor: Path,
    executor: Executor | None = None,
    state: Path | None = None,
    force: bool = False,
) -> dict:
    """The baseline and every (p_supervisor, alpha) condition; the JSON of the command. Trial
    ``k`` of every condition has seed ``seed + k``.

    Every trial is one job of a :mod:`robotctl.sweeps.runner` sweep on ``executor`` (default:
    one after the other in this process), resumable from ``state`` (``force``: start over).
    """
    def config(alpha: float, p: float, n: int, seed: int) -> RunConfig:
        return corridor_config(base, alpha=alpha, obstacles=obstacles, p_supervisor=p,
                               supervisor=supervisor, episodes=n, seed=seed)

    conditions = [(p, alpha) for p in p_supervisors for alpha in alphas]
    jobs = [Job(f"baseline/trial{k}", run_trial,
                {"config": config(base.tabular.alpha, 1.0, 1, seed + k)})
            for k in range(trials)]
    jobs += [Job(f"p_supervisor {p:g}/alpha {alpha:g}/trial{k}", run_trial,
                 {"config": config(alpha, p, episodes, seed + k)})
             for p, alpha in conditions for k in range(trials)]
    arguments = {"experiment": "corridor", "config": base.to_json(), "alphas": list(alphas),
                 "trials": trials, "seed": seed, "episodes": episodes, "obstacles": obstacles,
                 "p_supervisors": list(p_supervisors),
                 "supervisor_sha256": hashlib.sha256(Path(supervisor).read_bytes()).hexdigest()}

    def describe(key: str, trial: dict) -> str:
        goals = sum(e["outcome"] == "goal" for e in trial["episodes"])
        return f"{key}: {goals} of {len(trial['episodes'])} episodes reach the goal"

    with executor or LocalExecutor(1) as ex:
        done = run_jobs(jobs, ex, state=state, arguments=arguments, force=force,
                        label="corridor", describe=describe)
    baseline = condition([done[f"baseline/trial{k}"] for k in range(trials)],
                         obstacles=obstacles)
    rows = [condition([done[f"p_supervisor {p:g}/alpha {alpha:g}/trial{k}"]
                       for k in range(trials)], alpha=alpha, obstacles=obstacles, p_supervisor=p)
            for p, alpha in conditions]
    return {
        "baseline": {"trials": trials, "goal_trials": baseline["goal_episodes"],
                     "time_s": baseline["mean_s"], "fastest_s": baseline["fastest_s"],
                     "return": baseline["mean_return"], "obstacles": obstacles},
        "conditions": rows,
    }


def make_supervisor(base: RunConfig, path: Path, route: Sequence[str] = CORRIDOR_ROUTE) -> str:
    """Record ``route`` (default: the simulated course's scripted route) in the obstacle-free
    simulated course into the table file ``path``; returns the route's outcome."""
    config = dataclasses.replace(base, run=dataclasses.replace(
        base.run, task="corridor", driver="sim://corridor?seed=0"))
    with build_env(config) as env:
        table = SupervisorTable(env.task.deds)
        outcome = record_route(env, route, table)
    table.save(path)
    return outcome
