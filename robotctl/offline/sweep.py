"""A tuning sweep: annealing whose energies come from an executor, saved after every iteration.

The sweep's state file (``OUT`` with ``.state.json``, e.g. ``tune.state.json`` beside
``tune.json``) holds the arguments that determine the result and the history so far; it is
replaced atomically after every iteration. Started again with the same arguments, a sweep
continues from it; with other arguments it is refused (``force`` starts over). The executor, its
workers and the scheduler are not arguments of the result: a sweep begun locally may be resumed
on Dask.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from robotctl.common.atomic_files import write_json
from robotctl.errors import ConfigError
from robotctl.offline import paramtest
from robotctl.offline.annealing import Schedule, anneal, best
from robotctl.offline.data import Transitions
from robotctl.offline.space import default_params, space
from robotctl.sweeps.executors import Executor
from robotctl.sweeps.runner import read_state


def fingerprint(data: Transitions) -> str:
    """SHA-256 of the transitions' values: the same data, or not."""
    h = hashlib.sha256()
    for a in (data.state, data.action, data.reward, data.next_state, data.done):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


@dataclass
class Sweep:
    """One tuning sweep of ``learner`` on ``data`` (see the module docstring)."""

    data: Transitions
    learner: str
    schedule: Schedule
    repeats: int
    seed: int
    evaluations: int = 0
    resumed_from: int = 0
    history: list[dict] = field(default_factory=list)

    def arguments(self) -> dict[str, Any]:
        return {"learner": self.learner, "data_sha256": fingerprint(self.data),
                "transitions": len(self.data), "iterations": self.schedule.iterations,
                "t0": self.schedule.t0, "t_end": self.schedule.t_end, "repeats": self.repeats,
                "seed": self.seed}

    def load(self, path: Path, *, force: bool = False) -> None:
        """Take the history from the state file at ``path`` if there is one (and not ``force``).

        Raises:
            ConfigError: the file is unreadable or was written with other arguments.
        """
        saved = read_state(path, self.arguments(), force=force)
        if saved is None:
            return
        history = saved.get("history")
        if not isinstance(history, list):
            raise ConfigError(f"{path}: unreadable sweep state (no history); --force starts over")
        self.history = list(history)
        self.resumed_from = len(self.history)

    def run(self, executor: Executor, save: Path | None = None,
            on_iteration: Callable[[list[dict]], None] | None = None) -> list[dict]:
        """Anneal to the end, computing energies on ``executor``; saves to ``save`` after each
        iteration."""
        points = tuple(int(p) for p in paramtest.tail_points(paramtest.n_train_of(len(self.data))))

        def energy(params: dict[str, Any]) -> float:
            tasks = [paramtest.Repeat(self.data, self.learner, params, self.seed, r, points)
                     for r in range(self.repeats)]
            self.evaluations += 1
            return paramtest.energy(executor.map(paramtest.run_repeat, tasks))

        def iteration(history: list[dict]) -> None:
            self.history = history
            if save is not None:
                write_json(save, {"arguments": self.arguments(), "history": history})
            if on_iteration is not None:
                on_iteration(history)

        self.history = anneal(self.learner, energy, self.schedule, self.seed,
                              default_params(self.learner), history=self.history,
                              on_iteration=iteration)
        return self.history

    def result(self) -> dict[str, Any]:
        """``best_params``, ``best_energy``, ``default_energy``, the history and the space."""
        top = best(self.history)
        return {
            "learner": self.learner, "best_params": top["params"],
            "best_energy": top["energy"], "best_iteration": top["iteration"],
            "default_params": self.history[0]["params"],
            "default_energy": self.history[0]["energy"],
            "space": {p.name: list(p.values) for p in space(self.learner)},
            **{k: v for k, v in self.arguments().items() if k != "learner"},
            "evaluated_states": sum(not e["cached"] for e in self.history),
            "accepted": sum(e["accepted"] for e in self.history[1:]),
            "history": self.history,
        }
