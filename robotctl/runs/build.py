"""``build(config) -> Run``: the one composition root.

Every way of running robotctl (``robotctl sim``, the daemon, the profiler, the Gymnasium adapter)
turns a validated :class:`~robotctl.runs.config.RunConfig` into the same objects here: the driver
(``open_driver``), the camera and colour classifier the task needs, the task, the
:class:`~robotctl.loop.env.RobotEnv`, the learner and its background thread, the explorer, the
:class:`~robotctl.loop.controller.Controller`, and, given a run directory, the run store.

The :class:`~robotctl.runs.run.Run` records as it goes (see there). A run killed at any moment
leaves a consistent directory; ``resume=True`` continues it from its checkpoint: the unfinished
episode is dropped from the store and run again, so with the lockstep clock the finished run
equals an uninterrupted one. An interrupted run keeps the checkpoint of its last finished episode.

The store is never cut to match a checkpoint that is missing or older than the checkpoint
period explains: such a resume is refused (``CheckpointError``), ``run.db`` untouched. Nothing in
the run directory changes (no ``--force`` deletion, no new ``run.db``, no truncation) until the
driver, camera, classifier, task, learner and explorer have all been made.
"""

from __future__ import annotations

import contextlib
import json
import logging
from collections.abc import Callable
from pathlib import Path

from drivers.base import Camera, open_driver
from drivers.clock import RealClock
from robotctl.common import seeding
from robotctl.common.atomic_files import read_extra
from robotctl.errors import CheckpointError, ConfigError
from robotctl.learners import load_checkpoint, make_learner
from robotctl.loop.controller import Controller, EpisodeResult, StepRecord
from robotctl.loop.env import PromptResetter, Resetter, RobotEnv, SimResetter
from robotctl.loop.explore import ExploreConfig, make_explorer
from robotctl.loop.learner_thread import LearnerThread
from robotctl.loop.reflexes import Reflexes
from robotctl.runs.checkpoints import latest_checkpoint
from robotctl.runs.config import RunConfig, from_mapping
from robotctl.runs.directory import RunDirectory, refuse_symlinks
from robotctl.runs.dynamic_upa import DynamicUPA
from robotctl.runs.run import SUMMARY, Run, versions
from robotctl.runs.store import RunStore
from robotctl.tasks import RF_TASKS, CentreTask, CorridorTask, ObstacleTask, Task, WallTask
from robotctl.tasks.steering import SteeringTask
from robotctl.vision import ColourClassifier

log = logging.getLogger(__name__)

def stored_config(directory: Path) -> RunConfig:
    """The configuration a run directory was started with (for ``--resume``); a symlinked
    store is refused, as :class:`RunDirectory` refuses it."""
    refuse_symlinks(Path(directory) / "run.db")
    with RunStore.open(Path(directory) / "run.db") as store:
        data = store.run_info()["config"]
    return from_mapping(RunConfig, data, str(Path(directory) / "run.db"))


def make_task(config: RunConfig, image_size: tuple[int, int]) -> Task:
    """The task ``config.run.task`` names (``image_size``: the camera's, for camera tasks)."""
    if config.run.task == "centre":
        return CentreTask(config.centre, image_size, config.loop.action_time_s)
    if config.run.task == "corridor":
        return CorridorTask(config.corridor)
    if config.run.task == "obstacle":
        return ObstacleTask(config.obstacle)
    if config.run.task == "wall":
        return WallTask(config.wall)
    raise ConfigError(f"run.task: unknown task {config.run.task!r}")


def _learner_config(config: RunConfig):
    return {"wirefit": config.wirefit, "raster": config.raster, "rbf": config.rbf,
            "tabular": config.tabular, "compact": config.compact}.get(config.run.learner)


def build_env(
    config: RunConfig, *, resetter: Resetter | None = None, source: str = "config"
) -> RobotEnv:
    """The :class:`RobotEnv` of ``config``: the driver, the task, and the camera and colour
    classifier when the task senses colours (:func:`build` and ``robotctl teleop`` use it).

    The env owns what it opened (``env.close()`` releases it); if a step here fails, whatever
    was opened is closed again.
    """
    spec = config.run
    with contextlib.ExitStack() as stack:
        simulated = spec.driver_url.startswith("sim:")
        task = make_task(config, spec.image_size)  # checked before the link is opened
        # only a task that senses colours gets a camera and a classifier (and needs them named)
        needs_camera = task.uses_camera and bool(task.senses.colours)
        if needs_camera and spec.camera == "sim" and not simulated:
            raise ConfigError(f"{source}: run.camera: 'sim' needs a sim:// driver, got "
                              f"{spec.driver_url!r}; name a camera (opencv:0, picamera2, "
                              "replay:DIR)")
        if needs_camera and not spec.classifier and spec.camera != "sim":
            raise ConfigError(f"{source}: run.classifier: a real camera needs a colour "
                              "classifier file (make one with robotctl calibrate)")
        classifier = ColourClassifier.load(Path(spec.classifier)) if (
            needs_camera and spec.classifier) else None
        sim_options = {"realtime": spec.clock == "realtime"} if simulated else {}
        driver = stack.enter_context(open_driver(spec.driver_url, **sim_options))
        sim = driver.simulation
        camera: Camera | None = None
        if needs_camera:
            if sim is not None and spec.camera == "sim":
                camera, image_size = sim.camera, sim.camera.size
            else:
                from robotctl.vision.cameras import open_camera

                image_size = spec.image_size
                # a replay loops: a run outlasts any recording
                camera = stack.enter_context(open_camera(
                    spec.camera, width=image_size[0], height=image_size[1], loop=True))
            task = make_task(config, image_size)
            if classifier is None:
                classifier = ColourClassifier.fit(sim.calibration_samples())
            unknown = [c for c in task.senses.colours if c not in classifier.names]
            if unknown:
                raise ConfigError(f"{source}: {spec.task}.colour: {unknown[0]!r} is not a colour "
                                  f"the classifier knows ({', '.join(classifier.names)})")
        if isinstance(task, CorridorTask) and task.goal_scan is None:
            if sim is None:
                raise ConfigError(f"{source}: corridor.goal_scan: a real robot needs the stored "
                                  "goal scan (a JSON list of ranges, m)")
            task.capture_goal(driver, sim)
        env = RobotEnv(
            driver=driver, task=task,
            clock=sim.clock if sim is not None else RealClock(),
            resetter=SimResetter(sim) if sim is not None else (resetter or PromptResetter()),
            camera=camera, classifier=classifier, config=config.loop, seed=spec.seed,
        )
        stack.pop_all()
        return env


def identity(config: RunConfig) -> dict:
    """What makes a run the run it is, as JSON data: its ``[run]``, ``[loop]`` and ``[explore]``
    tables, its task's and its learner's, and ``[upa]`` for an RF task. A resume must find these
    unchanged; the other tables (another task's, ``[daemon]``'s) may differ, e.g. a newer
    version's default for a task the run does not do."""
    keep = {"run", "loop", "explore", config.run.task, config.run.learner}
    if config.run.task in RF_TASKS:
        keep.add("upa")
    return {k: v for k, v in json.loads(json.dumps(config.to_json())).items() if k in keep}


def _first_difference(a: object, b: object, where: str = "") -> str:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            if a.get(key) != b.get(key):
                return _first_difference(a.get(key), b.get(key), f"{where}.{key}".lstrip("."))
    return f"{where} ({a!r} there, {b!r} now)"


def build(
    config: RunConfig,
    *,
    out: Path | None = None,
    resume: bool = False,
    force: bool = False,
    resetter: Resetter | None = None,
    source: str = "config",
) -> Run:
    """Turn ``config`` into a :class:`Run` (see the module docstring).

    Args:
        config: the validated configuration.
        out: run directory to record into (None: record nothing).
        resume: continue the run in ``out`` (its config must equal ``config``).
        force: replace a run already in ``out``.
        resetter: how a real robot gets to its starts (default: ask at the terminal); a
            simulator always places its robot itself.
        source: what ``config`` came from, named in error messages.

    Everything that can be checked is checked before the robot link is opened; whatever was
    opened is closed again if a later step fails.
    """
    spec = config.run
    with contextlib.ExitStack() as stack:
        directory = store = evaluated = None
        results: list[EpisodeResult] = []
        previous: dict[str, float] = {}
        checkpoint, done = None, 0
        if out is not None:
            # checks and the lock only: nothing in the directory is deleted or created (but
            # the lock) until everything below has succeeded
            directory = stack.enter_context(RunDirectory(Path(out), resume=resume, force=force))
            if resume:
                store = stack.enter_context(RunStore.open(directory.db_path))
                # the stored config read as this version reads it: a table or key it adds
                # (absent from an older run's record) takes its default, as that run had it
                stored = from_mapping(RunConfig, store.run_info()["config"],
                                      str(directory.db_path))
                before, now = identity(stored), identity(config)
                if before != now:
                    raise ConfigError(f"{directory.path}: cannot resume with another configuration:"
                                      f" {_first_difference(before, now)}")
                checkpoint, done = latest_checkpoint(directory.path)
                _check_resumable(store, directory.path, checkpoint, done,
                                 config.daemon.checkpoint_every)
        env = stack.enter_context(build_env(config, resetter=resetter, source=source))
        task = env.task
        if checkpoint is not None:
            learner = load_checkpoint(checkpoint)
            if learner.kind != spec.learner:
                raise CheckpointError(f"{checkpoint}: holds a {learner.kind!r} learner, the "
                                      f"run's is {spec.learner!r}")
        else:
            learner = make_learner(spec.learner, state_dim=task.state_dim,
                                   action_dim=task.action_dim, config=_learner_config(config),
                                   seed=seeding.integer(spec.seed, "learner"),
                                   action_mask=task.deds.allowed_table if task.deds else None)
        # The random baseline acts uniformly at random by itself: nothing to explore on top.
        explore = ExploreConfig(mode="none") if spec.learner == "random" else config.explore
        thread = LearnerThread(learner, lockstep=spec.clock == "lockstep")
        dynamic = None
        if config.upa.dynamic:
            if not isinstance(task, SteeringTask):
                raise ConfigError(f"{source}: upa.dynamic: the {spec.task} task has no RF "
                                  "expression to tune")
            dynamic = DynamicUPA(task.rf, config.upa, sensor_range=task.state_bounds,
                                 components=task.state_dim)
            if checkpoint is not None:
                dynamic.restore(read_extra(checkpoint).get("dynamic_upa"), str(checkpoint))
        explorer = make_explorer(explore, learner=spec.learner, task=task)
        reflexes = _reflexes(config, task)
        # Everything that can fail before the first step has succeeded: only now is the
        # directory changed (the unfinished episode dropped, or the old run replaced).
        if directory is not None and store is not None:
            store.truncate(done)
            results = [EpisodeResult.from_json(row) for row in store.episodes()]
            if len(results) != done:
                raise CheckpointError(f"{checkpoint}: holds {done} episodes, the store "
                                      f"{len(results)}: the run directory is inconsistent")
            counts = store.counts()
            previous = {"offered": counts["experiences"], "learned": counts["learned"],
                        "wall_s": _previous_wall(directory.path / SUMMARY)}
            if done == spec.episodes:
                evaluated = _previous_evaluation(directory.path / SUMMARY, spec.eval_episodes)
        elif directory is not None:
            directory.clear()
            store = stack.enter_context(RunStore.create(
                directory.db_path, config=config.to_json(), seed=spec.seed,
                versions=versions()))
        hooks: list = [_recorder(store, env)] if store is not None else []
        if dynamic is not None:
            hooks.append(dynamic)
        controller = Controller(env=env, learner=thread, explorer=explorer, seed=spec.seed,
                                hooks=hooks, reflexes=reflexes)
        return Run(config, env, learner, thread, controller, directory, store, results=results,
                   previous=previous, evaluated=evaluated, dynamic=dynamic,
                   _stack=stack.pop_all())


def _check_resumable(store: RunStore, path: Path, checkpoint: Path | None, done: int,
                     every: int) -> None:
    """Refuse a resume that would delete finished episodes from ``run.db`` to match the
    checkpoint: none at all, or one older than the checkpoint period can explain (a kill
    between an episode's commit and its checkpoint leaves up to ``every`` episodes unlearned)."""
    counts = store.counts()
    episodes, experiences = counts["episodes"], counts["experiences"]
    if checkpoint is None and episodes > 0:
        what = "no checkpoint"
    elif checkpoint is not None and episodes > done + every:
        what = f"its newest checkpoint ({checkpoint.name}) has learned only {done}"
    else:
        return
    raise CheckpointError(
        f"{path}: run.db holds {episodes} episode{'' if episodes == 1 else 's'} and "
        f"{experiences} experience{'' if experiences == 1 else 's'} but {what}; nothing was "
        f"changed (resuming would delete them): restore checkpoint.npz, or start over with "
        f"--force (robotctl run: move the folder away), which deletes run.db, summary.json and "
        f"the plots")


def _reflexes(config: RunConfig, task: Task) -> Reflexes | None:
    """The RBF learner's learning reflexes, when it has them on and the task can steer."""
    rbf = config.rbf
    if config.run.learner != "rbf" or not rbf.reflexes or not isinstance(task, SteeringTask):
        return None
    return Reflexes(no_signal=rbf.no_signal, bump=rbf.bump, action=task.reflex_action())


def _recorder(store: RunStore, env: RobotEnv) -> Callable[[StepRecord], None]:
    """A step hook that queues every training experience for the store, and what a supervisor
    did at that step (non-blocking)."""
    def record(r: StepRecord) -> None:
        if r.evaluation:
            return
        e = r.experience
        store.add_experience(episode=r.episode, step=r.step, state=e.state, action=e.action,
                             reward=e.reward, next_state=e.next_state, done=e.done,
                             time_s=r.info["time_s"], learned=r.learned)
        if r.source in ("supervisor", "person"):
            store.add_intervention(episode=r.episode, step=r.step, kind=r.source,
                                   action=e.action)
        if r.vetoed is not None:
            store.add_intervention(episode=r.episode, step=r.step, kind="veto", action=r.vetoed)
        if r.added_reward:
            store.add_intervention(episode=r.episode, step=r.step, kind="reward",
                                   action=e.action, value=r.added_reward)
    return record


def _previous_evaluation(summary: Path, planned: int) -> dict | None:
    """The finished evaluation in ``summary`` (summary.json), or None."""
    try:
        evaluation = json.loads(summary.read_text())["evaluation"]
        return evaluation if planned and evaluation["episodes"] == planned else None
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _previous_wall(summary: Path) -> float:
    try:
        return float(json.loads(summary.read_text())["wall_s"])
    except (OSError, ValueError, KeyError, TypeError):
        return 0.0
