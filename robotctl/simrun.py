"""A headless simulated learning run: the simulator, the classifier, a learner, the loop.

:func:`run_sim` is what ``robotctl sim`` calls; it returns the run summary (the dict written to
``summary.json``). One seed drives everything (the simulator's sensor noise, the learner's weights
and replay, placements and exploration) through independent streams spawned from it, so the same
seed gives the same summary, apart from ``wall_s``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from drivers.base import open_driver
from robotctl.checkpoint import write_json
from robotctl.config import RunConfig
from robotctl.errors import ConfigError
from robotctl.explore import ExploreConfig, make_explorer
from robotctl.learners import make_learner
from robotctl.learning import LearnerThread
from robotctl.loop import Controller, EpisodeResult
from robotctl.tasks import TASKS, CentreTask, Task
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
    raise ConfigError(f"unknown task {run.task!r}, expected one of {TASKS}")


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
    """Run ``run`` and return its summary.

    With ``out``, summary.json is rewritten (atomically) after every episode, with
    ``"complete": false`` until the last one, and timing.json and checkpoint.npz are written when
    the run ends, also when it ends early (Ctrl-C, SIGTERM, an error): what was recorded stays.
    """
    if run.clock not in CLOCKS:
        raise ConfigError(f"clock must be one of {CLOCKS}, got {run.clock!r}")
    learner_seed, loop_seed = np.random.SeedSequence(run.seed).spawn(2)
    wall0 = time.monotonic()
    results: list[EpisodeResult] = []

    def summary(thread: LearnerThread) -> dict:
        return {
            "task": run.task,
            "learner": run.learner,
            "seed": run.seed,
            "clock": run.clock,
            "wall_s": round(time.monotonic() - wall0, 3),
            "complete": len(results) == run.episodes,
            "experiences_offered": thread.offered,
            "experiences_learned": thread.learned,
            "experiences_dropped": thread.dropped,
            "steps": sum(e.steps for e in results),
            "config": asdict(run.config),
            "episodes": [e.to_json() for e in results],
        }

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
        thread = LearnerThread(learner, lockstep=run.clock == "lockstep")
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

        def record(e: EpisodeResult) -> None:
            results.append(e)
            if out is not None:
                write_json(out / "summary.json", summary(thread))
            if on_episode is not None:
                on_episode(e)

        cpu0 = time.process_time()
        try:
            with thread:
                controller.run(run.episodes, record)
        finally:
            cpu = time.process_time() - cpu0
            if out is not None:  # the learner thread has stopped: its model and counts are final
                write_json(out / "summary.json", summary(thread))
                steps = controller.steps
                write_json(out / "timing.json", {
                    "wall_s": time.monotonic() - wall0, "cpu_s": cpu, "steps": steps,
                    "cpu_ms_per_step": 1000 * cpu / max(1, steps),
                })
                learner.save(out / "checkpoint.npz")
    return summary(thread)


def tail_mean(summary: dict, first: int, last: int) -> float:
    """Mean ``final_distance`` over episodes ``first``..``last`` (1-based, inclusive)."""
    rows = [e["final_distance"] for e in summary["episodes"] if first <= e["index"] + 1 <= last]
    return float(np.mean(rows)) if rows else float("nan")
