"""The learners by name, and checkpoints that remember which one they hold.

>>> learner = make_learner("wirefit", state_dim=2, action_dim=2, seed=0)
>>> policy = learner.snapshot()
>>> policy.greedy([0.5, 0.5]).shape
(2,)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from robotctl.common.atomic_files import load_npz
from robotctl.errors import CheckpointError, ConfigError
from robotctl.learners.base import Experience, Learner, Policy, WirePolicy
from robotctl.learners.compact import CompactConfig, CompactLearner
from robotctl.learners.rbf import RBFConfig, RBFLearner
from robotctl.learners.table import RasterConfig, RasterLearner
from robotctl.learners.tabular import TabularConfig, TabularLearner
from robotctl.learners.uniform import UniformLearner
from robotctl.learners.wirefit import WireFitConfig, WireFitLearner

__all__ = [
    "LEARNERS",
    "CompactConfig",
    "Experience",
    "Learner",
    "Policy",
    "RBFConfig",
    "RasterConfig",
    "TabularConfig",
    "WireFitConfig",
    "WirePolicy",
    "load_checkpoint",
    "make_learner",
]

LEARNERS = ("wirefit", "raster", "rbf", "random", "tabular", "compact")

_CONFIGS = {"wirefit": WireFitConfig, "raster": RasterConfig, "rbf": RBFConfig,
            "random": type(None), "tabular": TabularConfig, "compact": CompactConfig}


def make_learner(
    name: str,
    state_dim: int,
    action_dim: int,
    config: WireFitConfig | RasterConfig | RBFConfig | TabularConfig | CompactConfig
    | None = None,
    seed: int = 0,
    *,
    action_mask: np.ndarray | None = None,
) -> Learner:
    """A fresh learner of kind ``name`` (one of :data:`LEARNERS`).

    Args:
        name: one of :data:`LEARNERS`: "wirefit", "raster", "rbf" (growing RBF),
            "random", "tabular", which needs a discrete task's ``action_mask``, or "compact"
            (Q-learning on a compact IR state, the Khepera tasks').
        state_dim: length of a state vector.
        action_dim: length of an action vector (components in [-1, 1]).
        config: the learner's config dataclass, or ``None`` for its tuned defaults ("random"
            takes none).
        seed: seeds all of the learner's randomness; same seed, same results.
        action_mask: (states, actions) bool, the allowed pairs of a discrete task.

    Raises:
        ConfigError: unknown name, a config of another learner, "tabular" without a mask.
    """
    if name not in LEARNERS:
        raise ConfigError(f"learner: unknown {name!r}, expected one of {', '.join(LEARNERS)}")
    if config is not None and not isinstance(config, _CONFIGS[name]):
        raise ConfigError(
            f"learner {name!r}: got a {type(config).__name__}, expected "
            f"{_CONFIGS[name].__name__ if name != 'random' else 'no config'}"
        )
    if name == "wirefit":
        return WireFitLearner(state_dim, action_dim, config, seed)
    if name == "raster":
        return RasterLearner(state_dim, action_dim, config, seed)
    if name == "rbf":
        return RBFLearner(state_dim, action_dim, config, seed)
    if name == "compact":
        return CompactLearner(state_dim, action_dim, config, seed)
    if name == "tabular":
        if action_mask is None:
            raise ConfigError("learner 'tabular' needs a task with discrete states and actions "
                              "(e.g. corridor)")
        return TabularLearner(action_mask, config, seed)
    return UniformLearner(state_dim, action_dim, seed)


def load_checkpoint(path: Path) -> Learner:
    """The learner saved at ``path`` by ``Learner.save``, of the kind its header names.

    Raises:
        CheckpointError: missing, corrupt or unknown-kind file (the message names ``path``).
    """
    kind, arrays, meta = load_npz(path)
    classes = {"wirefit": WireFitLearner, "raster": RasterLearner, "rbf": RBFLearner,
               "random": UniformLearner, "tabular": TabularLearner, "compact": CompactLearner}
    if kind not in classes:
        raise CheckpointError(f"{path}: checkpoint holds a {kind!r}, not a learner")
    return classes[kind].restore(arrays, meta, str(path))
