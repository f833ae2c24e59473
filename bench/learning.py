"""What the learners learn on the centre task: robotctl's beside Stable-Baselines3's TD3 and SAC.

Every learner meets the same episodes: the same simulator, camera, classifier and stop-and-go
step (robotctl's through ``build()``, SB3's through the Gymnasium adapter ``robotctl.gym``, a
wrapper over the same RobotEnv), the same starts and sensor noise for a seed, and afterwards the
same greedy evaluation episodes (the evaluation stream, no exploration, no learning). SB3 runs
with its default hyper-parameters, ``learning_starts=100`` and one torch thread; TD3 with and
without N(0, 0.1) Gaussian action noise. Per learner and seed it measures:

* online: the mean final distance over the last 5 training episodes (exploring, learning);
* greedy: the mean final distance over the greedy evaluation episodes;
* first: the first episode whose 5-episode mean final distance is below 0.10;
* CPU ms per environment step (simulator, camera, classifier and learning, this process).

Prints a table (the median over seeds, and each seed), writes ``OUT/learning.json`` and a PNG of
the median learning curves, ``OUT/learning.png``. The runs go on the executors of ``robotctl
tune`` (``--executor``, ``--workers``: one process per core by default; ``--workers 1`` for the
CPU figures on a quiet machine) and resume from ``OUT/learning.state.json``. Needs the ``bench``
extra (torch 2.13.0 CPU, stable-baselines3) and the ``gym`` extra.

    python -m bench.learning --quick                # wirefit and TD3 + noise, 1 seed: ~1 min
    python -m bench.learning --seeds 0 1 2 3 4      # the full comparison (about 15 min)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from robotctl.commands import add_executor_arguments, open_executor_of
from robotctl.plots import median_curves
from robotctl.runs.build import build
from robotctl.runs.config import RunConfig, load_config
from robotctl.sweeps.runner import Job, run_jobs

PEERS = ("td3", "td3-noise", "sac")
THRESHOLD = 0.10


def first_below(finals: list[float], threshold: float = THRESHOLD, window: int = 5) -> int | None:
    """The first episode (1-based) whose mean final distance over it and the ``window - 1``
    before it is below ``threshold``; None if none is."""
    for end in range(window, len(finals) + 1):
        chunk = [d for d in finals[end - window:end] if math.isfinite(d)]
        if len(chunk) == window and sum(chunk) / window < threshold:
            return end
    return None


def _finals(rows: list[dict]) -> list[float]:
    return [math.nan if r["final_distance"] is None else r["final_distance"] for r in rows]


def run_robotctl(config: RunConfig, learner: str, seed: int, episodes: int,
                 eval_episodes: int) -> dict:
    spec = dataclasses.replace(config.run, task="centre", learner=learner, seed=seed,
                               episodes=episodes, eval_episodes=eval_episodes)
    cpu0 = time.process_time()
    with build(dataclasses.replace(config, run=spec)) as run:
        summary = run.execute()
        steps = run.controller.steps
    cpu = time.process_time() - cpu0
    return {"train": _finals(summary["episodes"]),
            "greedy": summary["evaluation"]["final_distance"] if eval_episodes else [],
            "cpu_ms_per_step": 1000 * cpu / steps}


def run_sb3(config: RunConfig, learner: str, seed: int, episodes: int, eval_episodes: int) -> dict:
    import gymnasium
    import torch
    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.callbacks import StopTrainingOnMaxEpisodes
    from stable_baselines3.common.noise import NormalActionNoise

    import robotctl.gym

    torch.set_num_threads(1)

    class Finals(gymnasium.Wrapper):
        """Keeps each finished episode's final distance and counts steps."""

        def __init__(self, env: gymnasium.Env) -> None:
            super().__init__(env)
            self.finals: list[float] = []
            self.steps = 0

        def step(self, action):
            obs, reward, terminated, truncated, info = self.env.step(action)
            self.steps += 1
            if terminated or truncated:
                self.finals.append(info.get("distance", math.nan))
            return obs, reward, terminated, truncated, info

    env = Finals(robotctl.gym.RobotctlEnv(seed=seed, config=config))
    try:
        kwargs: dict = {"learning_starts": 100, "seed": seed, "device": "cpu", "verbose": 0}
        if learner == "td3-noise":
            kwargs["action_noise"] = NormalActionNoise(np.zeros(2), 0.1 * np.ones(2))
        model = (SAC if learner == "sac" else TD3)("MlpPolicy", env, **kwargs)
        steps = episodes * config.centre.steps_per_episode
        cpu0 = time.process_time()
        model.learn(total_timesteps=steps, callback=StopTrainingOnMaxEpisodes(episodes))
        cpu = time.process_time() - cpu0
        train, learn_steps = list(env.finals), env.steps
        greedy = []
        for k in range(eval_episodes):
            obs, info = env.reset(options={"episode": k, "evaluation": True})
            done = False
            while not done:
                action, _ = model.predict(obs, deterministic=True)
                obs, _, terminated, truncated, info = env.step(action)
                done = terminated or truncated
            greedy.append(info.get("distance", math.nan))
    finally:
        env.close()
    return {"train": train, "greedy": greedy, "cpu_ms_per_step": 1000 * cpu / learn_steps}


def figures(result: dict) -> dict:
    """online, greedy, first and CPU of a run (its distances None or NaN where unknown, as a
    result read back from the sweep's JSON state has them)."""
    train = [math.nan if d is None else d for d in result["train"]]
    greedy = [g for g in result["greedy"] if g is not None and math.isfinite(g)]
    tail = [d for d in train[-5:] if math.isfinite(d)]
    return {
        "online": sum(tail) / len(tail) if tail else math.nan,
        "greedy": sum(greedy) / len(greedy) if greedy else math.nan,
        "first": first_below(train),
        "cpu_ms_per_step": result["cpu_ms_per_step"],
    }


def _median(values: list) -> float:
    known = [v for v in values if v is not None and math.isfinite(v)]
    return statistics.median(known) if known else math.nan


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--eval-episodes", type=int, default=16)
    p.add_argument("--learners", nargs="+", default=None,
                   help="robotctl learners (wirefit, raster, random) and SB3 peers "
                   f"({', '.join(PEERS)}); default wirefit and all three")
    p.add_argument("--config", type=Path, default=None, help="TOML run parameters for all")
    p.add_argument("--out", type=Path, default=Path("runs/bench-learning"))
    p.add_argument("--quick", action="store_true",
                   help="seed 0, 10 episodes, 4 evaluation episodes, wirefit and td3-noise "
                   "unless --learners says otherwise")
    add_executor_arguments(p)
    p.add_argument("--force", action="store_true",
                   help="start over (the sweep's state is OUT/learning.state.json)")
    args = p.parse_args()
    if args.quick:
        args.seeds, args.episodes, args.eval_episodes = [0], 10, 4
        args.learners = args.learners or ["wirefit", "td3-noise"]
    args.learners = args.learners or ["wirefit", *PEERS]
    config = load_config(args.config)
    args.out.mkdir(parents=True, exist_ok=True)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load {os.getloadavg()[0]:.2f}; {len(args.seeds)} seeds x {args.episodes} episodes, "
          f"{args.eval_episodes} greedy evaluation episodes", flush=True)
    jobs = [Job(f"{name}/seed{seed}", run_sb3 if name in PEERS else run_robotctl,
                {"config": config, "learner": name, "seed": seed, "episodes": args.episodes,
                 "eval_episodes": args.eval_episodes})
            for name in args.learners for seed in args.seeds]

    def describe(key: str, r: dict) -> str:
        f = figures(r)
        return (f"{key}: online {f['online']:.4f}, greedy {f['greedy']:.4f}, first below "
                f"{THRESHOLD} at {f['first']}, {f['cpu_ms_per_step']:.2f} ms CPU/step")

    with open_executor_of(args) as executor:
        done = run_jobs(jobs, executor, state=args.out / "learning.state.json",
                        arguments={"config": config.to_json(), "episodes": args.episodes,
                                   "eval_episodes": args.eval_episodes},
                        force=args.force, label="learning", describe=describe)
    results = {name: {seed: done[f"{name}/seed{seed}"] for seed in args.seeds}
               for name in args.learners}
    print(f"\nmedian over seeds {args.seeds}; online = last 5 training episodes; greedy = "
          f"{args.eval_episodes} evaluation episodes (final distance, lower is better)")
    print(f"{'learner':>10} {'online':>8} {'greedy':>8} {'first<0.1':>10} {'ms/step':>8}")
    table = {}
    for name, by_seed in results.items():
        fs = [figures(r) for r in by_seed.values()]
        row = {k: _median([f[k] for f in fs]) for k in ("online", "greedy", "first",
                                                        "cpu_ms_per_step")}
        table[name] = {"median": row, "seeds": {s: figures(r) for s, r in by_seed.items()}}
        print(f"{name:>10} {row['online']:8.4f} {row['greedy']:8.4f} {row['first']:10.1f} "
              f"{row['cpu_ms_per_step']:8.2f}")
    (args.out / "learning.json").write_text(json.dumps(
        {"table": table, "runs": results, "seeds": args.seeds, "episodes": args.episodes},
        indent=1, default=lambda v: None))
    median_curves({name: [[math.nan if d is None else d for d in r["train"]]
                          for r in by_seed.values()]
                   for name, by_seed in results.items()}, args.out / "learning.png",
                  threshold=THRESHOLD, title="centre task: robotctl beside Stable-Baselines3")
    print(f"wrote {args.out}/learning.json, learning.png")


if __name__ == "__main__":
    main()
