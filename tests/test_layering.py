"""The house's layering, checked from the source: which room may import which.

A room is a package of robotctl (``robotctl.loop``), a top-level module of robotctl
(``robotctl.cli``), ``drivers`` or ``sim_backend``. :data:`FLOORS` lists the rooms from the
bottom up; a room may import its own modules and any room on a floor below its own, never one
on its own floor or above. Every import counts: at module level, inside functions and under
``TYPE_CHECKING``. This file is the one place the layering is written down (the README's Layout
section describes it).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("robotctl", "drivers", "sim_backend")

FLOORS: tuple[frozenset[str], ...] = tuple(frozenset(f) for f in (
    {"robotctl"},  # the package's __init__: imports nothing of the project; its __version__
    {"robotctl.errors"},
    {"robotctl.common"},
    {"drivers", "robotctl.sweeps"},
    {"robotctl.reward", "robotctl.supervised", "robotctl.vision", "sim_backend"},
    {"robotctl.tasks", "robotctl.learners"},
    {"robotctl.loop"},
    {"robotctl.runs"},
    {"robotctl.daemon", "robotctl.experiments", "robotctl.profiling", "robotctl.offline",
     "robotctl.gym"},
    {"robotctl.view", "robotctl.plots"},
    {"robotctl.commands"},
    {"robotctl.cli"},
))
"""The rooms, floor by floor from the bottom."""

ONLY_FROM = {"sim_backend": {"robotctl.experiments"}}
"""Rooms that only the rooms named may import (besides themselves): robotctl reaches the
simulator through ``open_driver`` and ``Driver.simulation``, its experiments excepted."""

OPTIONAL = {
    "matplotlib": {"robotctl/plots.py"},
    "distributed": {"robotctl/sweeps/executors.py"},
    "dask": {"robotctl/sweeps/executors.py"},
    "gymnasium": {"robotctl/gym.py"},
    "aiohttp": {"robotctl/view/server.py", "robotctl/commands/view.py"},
    "picamera2": {"robotctl/vision/cameras.py"},
}
"""Optional and heavy libraries and the only files that import them."""

TOP_LEVEL = {"__init__", "cli", "errors", "gym", "plots"}
MAX_LINES = 600

FLOOR_OF = {room: i for i, floor in enumerate(FLOORS) for room in floor}


def module_name(path: Path) -> str:
    """``robotctl/loop/env.py`` -> ``robotctl.loop.env``; a package's ``__init__`` its name."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def room_of(module: str) -> str | None:
    """The room a project module belongs to (None: not the project's)."""
    parts = module.split(".")
    if parts[0] not in PACKAGES:
        return None
    if parts[0] != "robotctl":
        return parts[0]
    return "robotctl" if len(parts) == 1 else f"robotctl.{parts[1]}"


def imported(tree: ast.AST, module: str, is_package: bool) -> list[tuple[int, str]]:
    """Every module a source imports, anywhere in it: ``(line, dotted name)``. ``from pkg import
    name`` yields ``pkg.name``, as the name may be a submodule (``from robotctl import plots``);
    it is in ``pkg``'s room either way. A dunder (``from robotctl import __version__``) is the
    package's own attribute: it yields ``pkg``."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = module.split(".")
                anchor = anchor[:len(anchor) - node.level + (1 if is_package else 0)]
                base = ".".join(anchor + ([base] if base else []))
            found += [(node.lineno, base if alias.name.startswith("__") else
                       f"{base}.{alias.name}") for alias in node.names]
    return found


def violations(path: Path, source: str | None = None) -> list[str]:
    """What ``path`` (or ``source`` as if it were that file) imports against the layering."""
    source = path.read_text() if source is None else source
    module = module_name(path)
    here = room_of(module)
    tree = ast.parse(source, str(path))
    rel = path.relative_to(ROOT).as_posix()
    out: dict[tuple[int, str], str] = {}  # one report per line and room imported
    for line, name in imported(tree, module, path.name == "__init__.py"):
        top = name.split(".")[0]
        if top in OPTIONAL and rel not in OPTIONAL[top]:
            out[line, top] = f"{rel}:{line}: imports {name}; only {sorted(OPTIONAL[top])} may"
        room = room_of(name)
        if room is None or room == here:
            continue
        if room not in FLOOR_OF:
            out[line, room] = f"{rel}:{line}: imports {name}, of room {room}, on no floor"
            continue
        if room in ONLY_FROM and here not in ONLY_FROM[room]:
            out[line, room] = f"{rel}:{line}: imports {name}; only {sorted(ONLY_FROM[room])} may"
        if FLOOR_OF[room] >= FLOOR_OF[here]:
            out[line, room] = (f"{rel}:{line}: {here} (floor {FLOOR_OF[here]}) imports {name} "
                               f"({room}, floor {FLOOR_OF[room]}): upward or sideways")
    return list(out.values())


def sources() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


def test_every_room_is_on_a_floor():
    rooms = {room_of(module_name(p)) for p in sources()}
    assert rooms - set(FLOOR_OF) == set()
    assert set(FLOOR_OF) - rooms == set(), "FLOORS lists a room that no longer exists"


def test_no_import_goes_up_or_sideways():
    found = [v for p in sources() for v in violations(p)]
    assert found == []


@pytest.mark.parametrize("source", [
    "from robotctl.runs.build import build\n",
    "def f():\n    from robotctl.runs import build\n",
    "if TYPE_CHECKING:\n    from robotctl.loop.env import RobotEnv\n",
    "import robotctl.daemon.service\n",
    "from robotctl import plots\n",
])
def test_an_upward_import_in_reward_is_caught(source):
    path = ROOT / "robotctl" / "reward" / "expression.py"
    assert len(violations(path, source)) == 1


def test_a_sideways_import_and_the_simulator_outside_experiments_are_caught():
    assert violations(ROOT / "robotctl/tasks/base.py", "from robotctl.learners import Policy\n")
    assert violations(ROOT / "robotctl/loop/env.py", "def f():\n    import sim_backend.world\n")
    assert violations(ROOT / "robotctl/experiments/khepera.py", "import sim_backend.world\n") == []
    assert violations(ROOT / "robotctl/runs/build.py", "import matplotlib\n")
    assert violations(ROOT / "robotctl/offline/space.py", "from . import executors\n") == []
    assert violations(ROOT / "robotctl/offline/space.py", "from ..runs import store\n") == []
    assert violations(ROOT / "robotctl/runs/store.py", "from ..daemon import live\n")


def test_robotctl_top_level_holds_only_its_entry_points():
    assert {p.stem for p in (ROOT / "robotctl").glob("*.py")} == TOP_LEVEL


def test_no_module_is_over_600_lines():
    long = {p.relative_to(ROOT).as_posix(): n for p in sources()
            if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert long == {}


def test_the_controller_imports_no_simulator_module():
    """At run time too: what the daemon, the CLI and the loop load pulls in no simulator module
    (a dependency of a dependency would escape the source check)."""
    code = ("import sys, robotctl.cli, robotctl.runs.build, robotctl.daemon.service, "
            "robotctl.profiling.profiler, robotctl.loop.controller, robotctl.gym, robotctl.plots; "
            "print(sorted(m for m in sys.modules if m.startswith('sim_backend')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=ROOT)
    assert out.stdout.strip() == "[]"
