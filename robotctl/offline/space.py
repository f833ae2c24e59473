"""The tunable parameters of each learner: discrete lists under the seed's names.

Seed 003 tuned wire fitting over neurons per layer, the network's learning rate and momentum,
back-propagation iterations, the number of wires and of persistent-excitation samples (and the
wire-fitting rate, gradient iterations and Q-learning rate of its two-stage update, which
robotctl's learner does not have: it back-propagates the interpolator's error straight into the
network, so there are no separate wire targets to move, and a Q-learning rate would multiply the
error exactly as ``nn_lr`` does). The raster Q-learner: the state and action raster sizes and
the learning rate. Each :class:`Param` maps one name onto a field of
:class:`~robotctl.learners.WireFitConfig` or :class:`~robotctl.learners.RasterConfig`; every
default of those configs is on its list, so the defaults are a state of the search.

Held fixed, as in the seed, because they change what is predicted: the discount, 0 (see
:mod:`robotctl.offline.paramtest`), and for wire fitting the target, plain Q-learning
(advantage learning's wires hold advantages scaled by ``1/k``, not Q values).

A parameter file (``robotctl evaluate --params``) is a JSON or TOML table of these names, the
form ``robotctl tune`` writes as ``best_params`` (a tune JSON itself is accepted too)::

    {"neurons": 16, "nn_lr": 0.03, "excitation": 64}
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from robotctl.errors import ConfigError
from robotctl.learners import RasterConfig, WireFitConfig

OFFLINE_LEARNERS = ("wirefit", "raster")


@dataclass(frozen=True)
class Param:
    """One tunable parameter: ``values`` in search order, written to a config by ``apply``."""

    name: str
    values: tuple
    kind: type
    doc: str
    apply: Callable[[Any], dict[str, Any]]
    read: Callable[[Any], Any]


def _field(name: str, kind: type) -> tuple[Callable, Callable]:
    return (lambda v: {name: kind(v)}), (lambda cfg: getattr(cfg, name))


def _square(name: str) -> tuple[Callable, Callable]:
    """A size used for every layer / dimension: written as a tuple, read from its first entry."""
    return (lambda v: {name: (int(v),) * 2 if name == "hidden" else (int(v),)}), (
        lambda cfg: getattr(cfg, name)[0])


SPACES: dict[str, tuple[Param, ...]] = {
    "wirefit": (
        Param("neurons", (8, 16, 24, 32, 48, 64), int,
              "neurons in each of the two hidden layers (wirefit.hidden)", *_square("hidden")),
        Param("nn_lr", (0.001, 0.002, 0.005, 0.01, 0.02, 0.05), float,
              "learning rate of the back-propagation (wirefit.lr)", *_field("lr", float)),
        Param("momentum", (0.0, 0.5, 0.7, 0.8, 0.9, 0.95), float,
              "momentum of the weight updates, Adam's beta1 (wirefit.momentum)",
              *_field("momentum", float)),
        Param("backprop_iters", (1, 2, 3, 4), int,
              "back-propagation steps per chunk of samples (wirefit.backprop_iters)",
              *_field("backprop_iters", int)),
        Param("wires", (2, 3, 4, 6, 8, 12, 16), int,
              "wires the network outputs (wirefit.n_wires)", *_field("n_wires", int)),
        Param("excitation", (0, 8, 16, 32, 64, 128, 256), int,
              "persistent-excitation samples re-presented after each (wirefit.replay)",
              *_field("replay", int)),
    ),
    "raster": (
        Param("state_raster", (2, 3, 4, 5, 6, 8, 10, 12, 16), int,
              "cells per state dimension (raster.state_bins)", *_square("state_bins")),
        Param("action_raster", (2, 3, 4, 5, 6, 8), int,
              "cells per action dimension (raster.action_bins)", *_square("action_bins")),
        Param("lr", (0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0), float,
              "learning rate of Q-learning (raster.alpha)", *_field("alpha", float)),
    ),
}

_BASE = {
    "wirefit": WireFitConfig(gamma=0.0, target="q"),
    "raster": RasterConfig(gamma=0.0),
}


def space(learner: str) -> tuple[Param, ...]:
    """The parameters of ``learner`` (one of :data:`OFFLINE_LEARNERS`)."""
    if learner not in SPACES:
        raise ConfigError(f"--learner: {learner!r} has no parameters to test, expected one of "
                          f"{', '.join(OFFLINE_LEARNERS)}")
    return SPACES[learner]


def default_params(learner: str) -> dict[str, Any]:
    """The config defaults under the parameter names."""
    return {p.name: p.read(_BASE[learner]) for p in space(learner)}


def learner_config(learner: str, params: dict[str, Any], where: str = "params"):
    """The learner config for the parameter test: defaults, discount 0, then ``params``."""
    names = {p.name: p for p in space(learner)}
    changes: dict[str, Any] = {}
    for name, value in params.items():
        if name not in names:
            raise ConfigError(f"{where}: {name}: unknown parameter of {learner}; known: "
                              f"{', '.join(names)}")
        p = names[name]
        ok = isinstance(value, int | float) and not isinstance(value, bool) and (
            p.kind is float or float(value).is_integer())
        if not ok:
            expected = "an integer" if p.kind is int else "a number"
            raise ConfigError(f"{where}: {name}: expected {expected}, got {value!r}")
        changes.update(p.apply(value))
    try:
        return dataclasses.replace(_BASE[learner], **changes)
    except ConfigError as e:  # "<field>: expected ..." from the config's range checks
        raise ConfigError(f"{where}: {e}") from None


def index_state(learner: str, params: dict[str, Any]) -> dict[str, int]:
    """List positions of ``params`` (every value must be on its list)."""
    state = {}
    for p in space(learner):
        value = params[p.name]
        if value not in p.values:
            raise ConfigError(f"{p.name}: {value!r} is not on the search list {list(p.values)}")
        state[p.name] = p.values.index(value)
    return state


def params_of(learner: str, state: dict[str, int]) -> dict[str, Any]:
    """The parameter values of a search state (list positions)."""
    return {p.name: p.values[state[p.name]] for p in space(learner)}


def read_params(path: Path, learner: str) -> dict[str, Any]:
    """Parameters from a JSON or TOML file (by suffix; ``.json`` else TOML), checked against
    ``learner``'s names and the config's ranges. A ``robotctl tune`` JSON gives its
    ``best_params``."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such parameter file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: cannot read: {e}") from e
    try:
        data = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as e:
        kind = "JSON" if path.suffix == ".json" else "TOML"
        raise ConfigError(f"{path}: not valid {kind}: {e}") from None
    if isinstance(data, dict) and "best_params" in data and "history" in data:
        if data.get("learner") not in (None, learner):
            raise ConfigError(f"{path}: tuned for {data['learner']!r}, not {learner!r}")
        data = data["best_params"]
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a table of parameters, got {data!r}")
    learner_config(learner, data, str(path))  # checks names, types and ranges
    return dict(data)
