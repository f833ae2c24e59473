"""The supervisor: a table state code -> suggested action (seeds 001/002), and route recording.

The table is built in three layers, later ones overwriting earlier ones:

1. zero fill: Stop everywhere;
2. the systematic fill: in every state the first allowed of Forward, Right, Left (the clear
   bits' priority), and in goal-region states not facing the goal heading, Left (turning
   toward East, as the seeds do) where Left is allowed;
3. recorded (state, action) pairs of remote-controlled runs (``robotctl teleop --record``),
   in the order they were driven.

A table file holds only layer 3, readable and editable::

    {"format": "robotctl-supervisor-1",
     "fields": ["scan_match", "previous_action", ...],
     "pairs": [{"state": 36, "bits": "0000100100", "action": "forward"}, ...]}

``bits`` is for the reader (``state`` rules); ``fields`` must equal the state layout's names.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from robotctl.common.atomic_files import atomic_write
from robotctl.errors import ConfigError
from robotctl.supervised.actions import ACTIONS
from robotctl.supervised.deds import HEADINGS, Deds

FORMAT = "robotctl-supervisor-1"


class SupervisorTable:
    """Suggested action per state of ``deds``: the fills, then ``pairs`` in order.

    Attributes:
        actions: (n_states,) int, the suggested action code per state.
        pairs: the recorded (state, action code) pairs.
    """

    def __init__(self, deds: Deds, pairs: Iterable[tuple[int, int]] = ()) -> None:
        self.deds = deds
        self.actions = systematic_fill(deds)
        self.pairs: list[tuple[int, int]] = []
        for state, action in pairs:
            self.record(state, action)

    def record(self, state: int, action: int) -> None:
        """Overwrite the suggestion for ``state`` with ``action`` (a code of :data:`ACTIONS`)."""
        if not 0 <= int(state) < self.deds.n_states or not 0 <= int(action) < len(ACTIONS):
            raise ConfigError(f"supervisor pair ({state}, {action}): state must be in "
                              f"[0, {self.deds.n_states}), action in [0, {len(ACTIONS)})")
        self.actions[int(state)] = int(action)
        self.pairs.append((int(state), int(action)))

    def to_json(self) -> dict:
        return {"format": FORMAT, "fields": list(self.deds.fields),
                "pairs": [{"state": s, "bits": f"{s:0{self.deds.bits}b}", "action": ACTIONS[a]}
                          for s, a in self.pairs]}

    def save(self, path: Path) -> None:
        """Write the table file atomically (a reader never sees half of it)."""
        text = json.dumps(self.to_json(), indent=1).encode()
        atomic_write(Path(path), lambda f: f.write(text + b"\n"))

    @classmethod
    def load(cls, path: Path, deds: Deds) -> SupervisorTable:
        """Read a table file; ConfigError naming the file and the bad entry."""
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            raise ConfigError(f"{path}: no such supervisor table") from None
        except (OSError, UnicodeDecodeError) as e:
            raise ConfigError(f"{path}: cannot read: {e}") from e
        except ValueError as e:
            raise ConfigError(f"{path}: not valid JSON: {e}") from e
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise ConfigError(f"{path}: format: expected {FORMAT!r}, got "
                              f"{data.get('format') if isinstance(data, dict) else data!r}")
        if data.get("fields") != list(deds.fields):
            raise ConfigError(f"{path}: fields: the table is for {data.get('fields')!r}, the "
                              f"state layout has {list(deds.fields)}")
        pairs = data.get("pairs")
        if not isinstance(pairs, list):
            raise ConfigError(f"{path}: pairs: expected a list, got {pairs!r}")
        parsed = []
        for i, pair in enumerate(pairs):
            state = pair.get("state") if isinstance(pair, dict) else None
            action = pair.get("action") if isinstance(pair, dict) else None
            if isinstance(state, bool) or not isinstance(state, int) or not (
                    0 <= state < deds.n_states):
                raise ConfigError(f"{path}: pairs[{i}].state: expected an integer in "
                                  f"[0, {deds.n_states}), got {state!r}")
            if action not in ACTIONS:
                raise ConfigError(f"{path}: pairs[{i}].action: expected one of "
                                  f"{', '.join(ACTIONS)}, got {action!r}")
            parsed.append((state, ACTIONS.index(action)))
        return cls(deds, parsed)


def systematic_fill(deds: Deds) -> np.ndarray:
    """Layers 1 and 2 of the module docstring: (n_states,) action codes."""
    actions = np.zeros(deds.n_states, dtype=np.intp)
    heading = next((n for n, f in deds.fields.items() if f.kind == "heading"), None)
    region = next((n for n, f in deds.fields.items() if f.kind == "goal_region"), None)
    east = HEADINGS.index("E")
    left = ACTIONS.index("left")
    for s in range(deds.n_states):
        allowed = deds.allowed(s)
        for a in ("forward", "right", "left"):
            if allowed[ACTIONS.index(a)]:
                actions[s] = ACTIONS.index(a)
                break
        if heading and region:
            values = deds.decode(s)
            if values[region] and values[heading] != east and allowed[left]:
                actions[s] = left
    return actions
