"""A headless simulated learning run: the simulator, the classifier, a learner, the loop.

:func:`run_sim` is what ``robotctl sim`` calls; it returns the run summary (the dict written to
``summary.json``). One seed drives everything (the simulator's sensor noise, the learner's weights
and replay, placements and exploration) through independent streams spawned from it, so the same
seed gives the same summary, apart from ``wall_s``.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from drivers.base import open_driver
from robotctl.config import RunConfig
from robotctl.explore import ExploreConfig, make_explorer
from robotctl.learners import make_learner
from robotctl.learning import LearnerThread
from robotctl.loop import Controller, EpisodeResult
from robotctl.tasks import CentreTask, Task
from robotctl.vision import ColourClassifier
from sim_backend.camera import CeilingRenderer, Lighting

log = logging.getLogger(__name__)

CLOCKS = ("lockstep", "realtime")


@dataclass(frozen=True)
class SimRun:
    """What to run. ``config`` holds every tunable; the rest names the run."""

    task: str
    learner: str
    episodes: int
    seed: int
    clock: str = "lockstep"
    config: RunConfig = RunConfig()


def _learner_config(run: SimRun):
    return {"wirefit": run.config.wirefit, "raster": run.config.raster}.get(run.learner)


def make_task(run: SimRun, image_size: tuple[int, int]) -> Task:
    if run.task == "centre":
        return CentreTask(run.config.centre, image_size)
    raise ValueError(f"unknown task {run.task!r}")


def calibrate_from_renderer(
    renderer: CeilingRenderer, colours: tuple[str, ...], threshold: float = 3.0
) -> ColourClassifier:
    """Fit a classifier the way a user calibrates a real camera: sample each patch from a few
    poses and under a few lightings (gain 0.85-1.15), then fit."""
    samples: dict[str, list[np.ndarray]] = {c: [] for c in colours}
    patches = {p.name: p for p in renderer.patches}
    for colour in colours:
        x, y = patches[colour].centre_m
        for k, gain in enumerate((0.85, 1.0, 1.15)):
            pose = (x + 0.05 * (k - 1), y, k * 2.0)
            found = renderer.sample_patches(pose, Lighting(gain=gain))
            samples[colour].append(found[colour])
    return ColourClassifier.fit(
        {c: np.concatenate(s) for c, s in samples.items()}, threshold=threshold
    )


def run_sim(
    run: SimRun, out: Path | None = None, on_episode: Callable[[EpisodeResult], None] | None = None
) -> dict:
    """Run ``run`` and return its summary; with ``out``, also write summary.json, timing.json
    and checkpoint.npz there."""
    if run.clock not in CLOCKS:
        raise ValueError(f"clock must be one of {CLOCKS}, got {run.clock!r}")
    learner_seed, loop_seed = np.random.SeedSequence(run.seed).spawn(2)
    wall0 = time.monotonic()
    with open_driver(
        f"sim://{run.task}?seed={run.seed}", realtime=run.clock == "realtime"
    ) as driver:
        camera = driver.camera
        task = make_task(run, (camera.renderer.camera.width, camera.renderer.camera.height))
        classifier = calibrate_from_renderer(camera.renderer, task.colours)
        learner = make_learner(
            run.learner,
            state_dim=task.state_dim,
            action_dim=task.action_dim,
            config=_learner_config(run),
            seed=int(learner_seed.generate_state(1)[0]),
        )
        # The random baseline acts uniformly at random by itself: nothing to explore on top.
        explore = ExploreConfig(mode="none") if run.learner == "random" else run.config.explore
        explorer = make_explorer(explore, learner=run.learner)
        with LearnerThread(learner, lockstep=run.clock == "lockstep") as thread:
            controller = Controller(
                driver=driver,
                camera=camera,
                classifier=classifier,
                task=task,
                learner=thread,
                explorer=explorer,
                clock=driver.clock,
                rng=np.random.default_rng(loop_seed),
                config=run.config.loop,
            )
            cpu0 = time.process_time()
            episodes = controller.run(run.episodes, on_episode)
            cpu = time.process_time() - cpu0
        offered, learned = thread.offered, thread.learned
    wall = time.monotonic() - wall0
    summary = {
        "task": run.task,
        "learner": run.learner,
        "seed": run.seed,
        "clock": run.clock,
        "wall_s": round(wall, 3),
        "experiences_offered": offered,
        "experiences_learned": learned,
        "experiences_dropped": offered - learned,
        "steps": controller.steps,
        "config": asdict(run.config),
        "episodes": [e.to_json() for e in episodes],
    }
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
        timing = {
            "wall_s": wall,
            "cpu_s": cpu,
            "steps": controller.steps,
            "cpu_ms_per_step": 1000 * cpu / max(1, controller.steps),
        }
        (out / "timing.json").write_text(json.dumps(timing, indent=1) + "\n")
        learner.save(out / "checkpoint.npz")
    return summary


def tail_mean(summary: dict, first: int, last: int) -> float:
    """Mean ``final_distance`` over episodes ``first``..``last`` (1-based, inclusive)."""
    rows = [e["final_distance"] for e in summary["episodes"] if first <= e["index"] + 1 <= last]
    return float(np.mean(rows)) if rows else float("nan")
