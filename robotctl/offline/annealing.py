"""Simulated annealing over a learner's parameter lists, with a history that a sweep resumes from.

A state is one position on every list of :mod:`robotctl.offline.space`; it starts at the
learner's defaults. Iteration ``i`` (1 .. ``iterations``) draws from its own generator
``seeding.generator(seed, "anneal", i)``: a neighbour (one parameter, chosen uniformly, moved to
an adjacent value on its list, up or down uniformly among those that exist) and one uniform
number ``u``. The neighbour is accepted if its energy is not higher, or else if
``u < exp(-(E_new - E_current) / T_i)`` (the Metropolis rule). The temperature falls
geometrically from ``t0`` to ``t_end`` over the iterations, both relative to the default state's
energy (``T_i = E_default * t0 * (t_end / t0) ** ((i - 1) / (iterations - 1))``), so one
setting suits error scales of any size.

The energy of a state is computed once: a state met again takes its energy from the history
(``cached``). Because every draw depends only on ``(seed, i)`` and the energies only on the
state, a sweep restarted from the history of its first ``k`` iterations continues exactly as the
uninterrupted one would, and which executor computes the energies does not matter.

History entries (JSON): ``{"iteration", "params", "energy", "temperature", "accepted",
"cached", "current_energy", "best_energy"}``; iteration 0 is the default state.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from robotctl.common import seeding
from robotctl.offline.space import index_state, params_of, space


@dataclass(frozen=True)
class Schedule:
    """``iterations`` proposals, temperatures from ``t0`` to ``t_end`` (relative, see module)."""

    iterations: int
    t0: float = 0.1
    t_end: float = 0.002

    def __post_init__(self) -> None:
        if self.iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {self.iterations}")
        if not (0 < self.t_end <= self.t0 and math.isfinite(self.t0)):
            raise ValueError(f"need 0 < t_end <= t0, got t0 {self.t0}, t_end {self.t_end}")

    def temperature(self, i: int, scale: float) -> float:
        """Temperature of iteration ``i`` (1-based) for energies of size ``scale``."""
        if self.iterations == 1:
            return self.t0 * scale
        return scale * self.t0 * (self.t_end / self.t0) ** ((i - 1) / (self.iterations - 1))


def accept(e_new: float, e_old: float, temperature: float, u: float) -> bool:
    """The Metropolis rule: always downhill (or level), uphill with ``exp(-dE / T)``."""
    if e_new <= e_old:
        return True
    if temperature <= 0:
        return False
    return u < math.exp(-(e_new - e_old) / temperature)


def neighbour(state: dict[str, int], sizes: dict[str, int], rng: np.random.Generator
              ) -> dict[str, int]:
    """``state`` with one parameter moved to an adjacent position of its list."""
    movable = [name for name, n in sizes.items() if n > 1]
    name = movable[int(rng.integers(len(movable)))]
    at = state[name]
    moves = [d for d in (-1, 1) if 0 <= at + d < sizes[name]]
    return {**state, name: at + moves[int(rng.integers(len(moves)))]}


def _key(params: dict[str, Any]) -> str:
    return json.dumps(params, sort_keys=True)


Energy = Callable[[dict[str, Any]], float]


def anneal(
    learner: str,
    energy: Energy,
    schedule: Schedule,
    seed: int,
    defaults: dict[str, Any],
    *,
    history: Sequence[dict] = (),
    on_iteration: Callable[[list[dict]], None] | None = None,
) -> list[dict]:
    """Run (or continue) the annealing; returns the whole history.

    Args:
        learner: whose parameter lists (:func:`robotctl.offline.space.space`) to search.
        energy: the objective of a parameter set (lower is better).
        schedule: iterations and temperatures.
        seed: seed of the proposals and acceptances.
        defaults: the starting state (every value on its list).
        history: entries of an earlier, interrupted sweep with the same arguments.
        on_iteration: called with the history after every iteration (to save it).
    """
    sizes = {p.name: len(p.values) for p in space(learner)}
    entries = [dict(e) for e in history]
    if not entries:
        e0 = energy(defaults)
        entries.append({"iteration": 0, "params": dict(defaults), "energy": e0,
                        "temperature": None, "accepted": True, "cached": False,
                        "current_energy": e0, "best_energy": e0})
        if on_iteration is not None:
            on_iteration(entries)
    cache = {_key(e["params"]): e["energy"] for e in entries}
    scale = entries[0]["energy"]
    current = entries[0]
    for e in entries[1:]:
        if e["accepted"]:
            current = e
    best_energy = min(e["energy"] for e in entries)
    for i in range(len(entries), schedule.iterations + 1):
        rng = seeding.generator(seed, "anneal", i)
        state = neighbour(index_state(learner, current["params"]), sizes, rng)
        u = float(rng.random())
        params = params_of(learner, state)
        key = _key(params)
        cached = key in cache
        e_new = cache[key] if cached else energy(params)
        cache[key] = e_new
        t = schedule.temperature(i, scale)
        ok = accept(e_new, current["energy"], t, u)
        best_energy = min(best_energy, e_new)
        entry = {"iteration": i, "params": params, "energy": e_new, "temperature": t,
                 "accepted": ok, "cached": cached,
                 "current_energy": e_new if ok else current["energy"],
                 "best_energy": best_energy}
        entries.append(entry)
        if ok:
            current = entry
        if on_iteration is not None:
            on_iteration(entries)
    return entries


def best(history: Sequence[dict]) -> dict:
    """The entry with the lowest energy (the earliest of equals)."""
    return min(history, key=lambda e: (e["energy"], e["iteration"]))
