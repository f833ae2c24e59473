"""The seeds' corridor course, scaled for a Thymio (seeds 001/002, lengths x 0.2).

Three corridors 0.36 m wide (a Thymio is 0.11 m across; 0.18 m to each wall is inside the
0.2 m side threshold, so both sides read blocked, as at the seeds' start, state 36): corridor 1
runs East from the start, hallway 2 turns off it to the right (South), corridor 3 turns off that
to the left (East) and holds the goal. Each corridor ends 0.24 m beyond the centre line of the
next one (a small alcove), so a robot moving 0.1 m per Forward that stops where the front reads
blocked (forward component < 0.29 m) stands on the next corridor's centre line: from the start,
7 Forward, 2 Right, 9 Forward and 2 Left reach the goal pose facing East, 20 moves as in the
seeds' supervised baseline.

The robustness variant adds two boxes against the walls (the seeds' trashcan and chair, scaled):
each narrows a corridor without closing it.
"""

from __future__ import annotations

from sim_backend.world import Wall

CORRIDOR_START = (0.5, 3.2, 0.0)
"""Start pose (x m, y m, heading rad): corridor 1, facing East."""
CORRIDOR_GOAL = (1.2, 2.3, 0.0)
"""Goal pose: the entrance of corridor 3, facing East."""
CORRIDOR_ROUTE = ("forward",) * 7 + ("right",) * 2 + ("forward",) * 9 + ("left",) * 2
"""The moves a person drives from the start to the goal."""

_HALF_M = 0.18  # half a corridor's width, m
_ALCOVE_M = 0.24  # end wall beyond the next corridor's centre line, m


def _box(x0: float, y0: float, x1: float, y1: float) -> list[Wall]:
    return [((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)), ((x1, y1), (x0, y1)), ((x0, y1), (x0, y0))]


def corridor_walls(*, obstacles: bool) -> tuple[Wall, ...]:
    """The course's walls; with ``obstacles`` the trashcan and the chair."""
    y1, x2, y3 = 3.2, 1.2, 2.3  # centre lines of corridor 1, hallway 2, corridor 3
    h, a = _HALF_M, _ALCOVE_M
    west, east1, floor2, east3 = 0.2, x2 + a, y3 - a, 2.8
    walls: list[Wall] = [
        ((west, y1 + h), (east1, y1 + h)),  # corridor 1 north
        ((west, y1 - h), (west, y1 + h)),  # corridor 1 west end
        ((east1, y1 - h), (east1, y1 + h)),  # corridor 1 east end
        ((west, y1 - h), (x2 - h, y1 - h)),  # corridor 1 south, up to the hallway
        ((x2 + h, y1 - h), (east1, y1 - h)),  # corridor 1 south, alcove
        ((x2 - h, y1 - h), (x2 - h, floor2)),  # hallway west
        ((x2 + h, y1 - h), (x2 + h, y3 + h)),  # hallway east, up to corridor 3
        ((x2 - h, floor2), (x2 + h, floor2)),  # hallway floor
        ((x2 + h, floor2), (x2 + h, y3 - h)),  # alcove side
        ((x2 + h, y3 + h), (east3, y3 + h)),  # corridor 3 north
        ((x2 + h, y3 - h), (east3, y3 - h)),  # corridor 3 south
        ((east3, y3 - h), (east3, y3 + h)),  # corridor 3 east end
    ]
    if obstacles:
        walls += _box(0.80, y1 + h - 0.06, 0.86, y1 + h)  # trashcan on corridor 1's north wall
        walls += _box(x2 - h, 2.70, x2 - h + 0.05, 2.78)  # chair on the hallway's west wall
    return tuple(walls)
