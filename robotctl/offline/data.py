"""A run directory's experiences as arrays: the input of the parameter test and of tuning.

Any run directory will do (``robotctl record``, ``robotctl sim``, the daemon on a robot, even one
killed by SIGKILL: the store is WAL SQLite and every committed row is readable). Rows whose
reward or vectors are not finite cannot be scored and are left out (counted in ``dropped``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robotctl.errors import ConfigError, StoreError
from robotctl.runs.store import RunStore


@dataclass(frozen=True)
class Transitions:
    """``N`` recorded transitions as columns: ``state`` and ``next_state`` (N, state_dim),
    ``action`` (N, action_dim), ``reward`` (N,), ``done`` (N,) bool."""

    state: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_state: np.ndarray
    done: np.ndarray
    source: str = ""
    dropped: int = 0

    def __len__(self) -> int:
        return len(self.reward)

    @property
    def state_dim(self) -> int:
        return self.state.shape[1]

    @property
    def action_dim(self) -> int:
        return self.action.shape[1]


def load(directory: Path) -> Transitions:
    """The experiences of the run in ``directory``, ordered by (episode, step).

    Raises:
        ConfigError: no such folder, or no ``run.db`` in it.
        StoreError: not a run store, unreadable, or holding no usable experience.
    """
    directory = Path(directory)
    if not directory.is_dir():
        what = "is not a folder" if directory.exists() else "no such folder"
        raise ConfigError(f"{directory}: {what}; give a run directory (robotctl record --out)")
    db = directory / "run.db"
    if not db.is_file():
        raise ConfigError(f"{directory}: not a run directory (no run.db); record one with "
                          "robotctl record")
    with RunStore.open(db) as store:
        rows = store.experiences()
    n = len(rows["reward"])
    if n == 0:
        raise StoreError(f"{db}: holds no experiences; nothing to evaluate")
    ok = np.isfinite(rows["reward"])
    for name in ("state", "action", "next_state"):
        ok &= np.isfinite(rows[name]).all(axis=1)
    if not ok.any():
        raise StoreError(f"{db}: none of its {n} experiences has a finite reward and vectors")
    return Transitions(
        state=rows["state"][ok], action=rows["action"][ok], reward=rows["reward"][ok],
        next_state=rows["next_state"][ok], done=rows["done"][ok], source=str(directory),
        dropped=int(n - ok.sum()),
    )
