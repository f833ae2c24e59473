"""Run configuration: a TOML file mapped onto frozen dataclasses.

Each table of the file fills the dataclass of the same name in :class:`RunConfig`; a missing key
keeps its default, an unknown key or a value of the wrong type is a :class:`ConfigError` naming the
file, the key and what was expected. Example::

    [loop]
    action_time_s = 0.5

    [wirefit]
    hidden = [32, 32]
    replay = 32

    [explore]
    mode = "epsilon"
    epsilon = 0.5
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from robotctl.common.checks import (
    MAX_DURATION_S,
    MAX_EPISODES,
    MAX_SEED,
    count,
    require,
    within,
)
from robotctl.errors import ConfigError
from robotctl.learners import LEARNERS
from robotctl.learners.compact import CompactConfig
from robotctl.learners.rbf import RBFConfig
from robotctl.learners.table import RasterConfig
from robotctl.learners.tabular import TabularConfig
from robotctl.learners.wirefit import WireFitConfig
from robotctl.loop.env import LoopConfig
from robotctl.loop.explore import ExploreConfig
from robotctl.reward.tuning import UPAConfig
from robotctl.tasks import TASKS
from robotctl.tasks.centre import CentreConfig
from robotctl.tasks.corridor import CorridorConfig
from robotctl.tasks.obstacle import ObstacleConfig
from robotctl.tasks.wall import WallConfig

CLOCKS = ("lockstep", "realtime")


@dataclass(frozen=True)
class RunSpec:
    """What to run (TOML table ``[run]``; ``robotctl sim``'s flags override it).

    Attributes:
        task: the task to learn, one of :data:`robotctl.tasks.TASKS`.
        learner: one of :data:`robotctl.learners.LEARNERS` ("random" is the baseline).
        episodes: episodes in the run, in [1, 10^6].
        eval_episodes: greedy evaluation episodes after the last one, in [0, 10^6]: the learned
            policy's greedy action, no exploration, no learning, starts of their own.
        seed: seed of every random choice, in [0, 2**63 - 1].
        clock: "lockstep" (learn every experience, deterministic) or "realtime" (wall-clock
            timing, the learner drops experiences that arrive while it is busy).
        driver: robot link URL; "" is the simulator, ``sim://<task>?seed=<seed>``.
        camera: "sim" (the simulator driver's camera), ``opencv:<index or device>``,
            ``picamera2`` or ``replay:<folder or file>``.
        classifier: colour classifier file from ``robotctl calibrate``; "" calibrates from the
            simulator's ground truth (simulator only).
        image_size: (width, height) of a real camera's frames, pixels, each at most 8192.
    """

    task: str = "centre"
    learner: str = "wirefit"
    episodes: int = 30
    eval_episodes: int = 16
    seed: int = 0
    clock: str = "lockstep"
    driver: str = ""
    camera: str = "sim"
    classifier: str = ""
    image_size: tuple[int, int] = (320, 240)

    def __post_init__(self) -> None:
        require("task", self.task, self.task in TASKS, f"one of {', '.join(TASKS)}")
        require("learner", self.learner, self.learner in LEARNERS,
                f"one of {', '.join(LEARNERS)}")
        require("episodes", self.episodes, count(self.episodes, 1, MAX_EPISODES),
                f"an integer in [1, {MAX_EPISODES}]")
        require("eval_episodes", self.eval_episodes, count(self.eval_episodes, 0, MAX_EPISODES),
                f"an integer in [0, {MAX_EPISODES}]")
        require("seed", self.seed, count(self.seed, 0, MAX_SEED),
                "an integer in [0, 2**63 - 1]")
        require("clock", self.clock, self.clock in CLOCKS, f"one of {', '.join(CLOCKS)}")
        require("image_size", self.image_size,
                0 < self.image_size[0] <= 8192 and self.image_size[0] % 2 == 0
                and 0 < self.image_size[1] <= 8192 and self.image_size[1] % 4 == 0,
                "[width, height] up to 8192 with an even width and a height divisible by 4")

    @property
    def driver_url(self) -> str:
        """The robot link: ``driver``, or the task's simulator seeded with ``seed``."""
        return self.driver or f"sim://{self.task}?seed={self.seed}"


@dataclass(frozen=True)
class DaemonConfig:
    """The on-board daemon, ``robotctl run`` (TOML table ``[daemon]``).

    Attributes:
        run_dir: the run directory; relative to ``$STATE_DIRECTORY`` when systemd sets it, else
            to the working folder. An existing run there is resumed.
        socket: the control socket; relative to ``$RUNTIME_DIRECTORY`` when set, else to
            ``run_dir``.
        socket_mode: permission bits of the socket, no access for others (e.g. 0o660).
        reset_timeout_s: how long a real robot's reset waits for ``reset-done``, s, in
            [0, 86400]; 0 waits for ever.
        reconnect_min_s: first wait after the robot link is lost, s, in (0, 3600]; doubles each
            try ...
        reconnect_max_s: ... up to this, s, in [reconnect_min_s, 3600].
        checkpoint_every: episodes between checkpoints, in [1, 10^6].
    """

    run_dir: str = "run"
    socket: str = "robotctl.sock"
    socket_mode: int = 0o660
    reset_timeout_s: float = 0.0
    reconnect_min_s: float = 0.5
    reconnect_max_s: float = 30.0
    checkpoint_every: int = 1

    def __post_init__(self) -> None:
        require("run_dir", self.run_dir, bool(self.run_dir), "a folder name")
        require("socket", self.socket, bool(self.socket), "a file name")
        require("socket_mode", oct(self.socket_mode),
                0 <= self.socket_mode <= 0o777 and not self.socket_mode & 0o007
                and self.socket_mode & 0o600 == 0o600,
                "permission bits with read and write for the owner and none for others, "
                "e.g. 0o660")
        require("reset_timeout_s", self.reset_timeout_s, within(self.reset_timeout_s, 0, 86400),
                "a duration in [0, 86400] s")
        require("reconnect_min_s", self.reconnect_min_s,
                within(self.reconnect_min_s, 0, MAX_DURATION_S) and self.reconnect_min_s > 0,
                f"a duration in (0, {MAX_DURATION_S:g}] s")
        require("reconnect_max_s", self.reconnect_max_s,
                within(self.reconnect_max_s, self.reconnect_min_s, MAX_DURATION_S),
                f"a duration in [reconnect_min_s, {MAX_DURATION_S:g}] s")
        require("checkpoint_every", self.checkpoint_every,
                count(self.checkpoint_every, 1, MAX_EPISODES), f"an integer in [1, {MAX_EPISODES}]")


@dataclass(frozen=True)
class RunConfig:
    """Everything a run can be configured with; one field per TOML table."""

    run: RunSpec = field(default_factory=RunSpec)
    loop: LoopConfig = field(default_factory=LoopConfig)
    centre: CentreConfig = field(default_factory=CentreConfig)
    corridor: CorridorConfig = field(default_factory=CorridorConfig)
    obstacle: ObstacleConfig = field(default_factory=ObstacleConfig)
    wall: WallConfig = field(default_factory=WallConfig)
    wirefit: WireFitConfig = field(default_factory=WireFitConfig)
    raster: RasterConfig = field(default_factory=RasterConfig)
    rbf: RBFConfig = field(default_factory=RBFConfig)
    tabular: TabularConfig = field(default_factory=TabularConfig)
    compact: CompactConfig = field(default_factory=CompactConfig)
    explore: ExploreConfig = field(default_factory=ExploreConfig)
    upa: UPAConfig = field(default_factory=UPAConfig)
    daemon: DaemonConfig = field(default_factory=DaemonConfig)

    def to_json(self) -> dict:
        """The config as plain JSON data (what the run store and summary.json keep)."""
        return dataclasses.asdict(self)


def _convert(value: Any, kind: Any, where: str) -> Any:
    """Check ``value`` against the annotation ``kind`` (str, int, float, bool, tuple, Literal)."""
    origin = typing.get_origin(kind)
    if origin is typing.Literal:
        if value not in typing.get_args(kind):
            raise ConfigError(f"{where}: expected one of {typing.get_args(kind)}, got {value!r}")
        return value
    if origin in (typing.Union, types.UnionType):
        errors = []
        for option in typing.get_args(kind):
            try:
                return _convert(value, option, where)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[-1])
    if dataclasses.is_dataclass(kind):
        return from_mapping(kind, value, where.split(": ")[0], where.partition(": ")[2])
    if kind is type(None):
        if value is not None:
            raise ConfigError(f"{where}: expected nothing, got {value!r}")
        return None
    if origin is tuple:
        args = typing.get_args(kind)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(
            _convert(v, a, f"{where}[{i}]")
            for i, (v, a) in enumerate(zip(value, args, strict=True))
        )
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"{where}: cannot read a value of type {kind}")


def _named(data: Any, kind: Any, where: str, table: str) -> dict[str, Any]:
    """A table of named entries (``dict[str, kind]``: e.g. a reward's estimators), each checked
    like a key of its own."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: {table}: expected a table, got {data!r}")
    if dataclasses.is_dataclass(kind):
        return {k: from_mapping(kind, v, where, f"{table}.{k}") for k, v in data.items()}
    return {k: _convert(v, kind, f"{where}: {table}.{k}") for k, v in data.items()}


def from_mapping(cls: type, data: Any, where: str, table: str = "") -> Any:
    """Build dataclass ``cls`` from a mapping, rejecting unknown keys, wrong types and values out
    of range; errors read ``<where>: <table>.<key>: ...`` (``where`` names the file)."""
    dotted = f"{table}." if table else ""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: {table or 'the file'}: expected a table, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: {dotted}{unknown[0]}: unknown key; known keys in "
                          f"{table or 'the file'}: {', '.join(fields)}")
    values = {}
    for name, value in data.items():
        kind = hints[name]
        if dataclasses.is_dataclass(kind):
            values[name] = from_mapping(kind, value, where, f"{dotted}{name}")
        elif typing.get_origin(kind) is dict:
            values[name] = _named(value, typing.get_args(kind)[1], where, f"{dotted}{name}")
        else:
            values[name] = _convert(value, kind, f"{where}: {dotted}{name}")
    try:
        return cls(**values)
    except ConfigError as e:  # a range check: "<key>: expected ..."
        raise ConfigError(f"{where}: {dotted}{e}") from e
    except (ValueError, TypeError) as e:
        raise ConfigError(f"{where}: {table or 'the file'}: {e}") from e


def load_config(path: Path | None) -> RunConfig:
    """Read a run configuration file; ``None`` gives the defaults."""
    if path is None:
        return RunConfig()
    path = Path(path)
    try:
        text = path.read_text()
        data = tomllib.loads(text)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such configuration file") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a folder, not a configuration file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: cannot read: {e}") from e
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from e
    try:
        return from_mapping(RunConfig, data, str(path))
    except ConfigError as e:
        raise ConfigError(with_line(str(e), str(path), text)) from None


_HEADER = re.compile(r"\s*\[\s*([A-Za-z0-9_.\s-]+?)\s*\]\s*(?:#.*)?$")
_KEY = re.compile(r"\s*([A-Za-z0-9_-]+)\s*=")


def with_line(message: str, where: str, text: str) -> str:
    """``"<where>: <key>: ..."`` as ``"<where>: line N: <key>: ..."``, N the line of the TOML
    ``text`` that sets ``key`` (or the nearest enclosing table or inline table); unchanged when
    the message names no key found in the text."""
    head = f"{where}: "
    if not message.startswith(head):
        return message
    key = message[len(head):].split(":", 1)[0].strip()
    best, best_len = None, 0
    table = ""
    for number, line in enumerate(text.splitlines(), 1):
        m = _HEADER.match(line)
        if m:
            table = ".".join(part.strip() for part in m.group(1).split("."))
            path = table
        elif (m := _KEY.match(line)) is not None:
            path = f"{table}.{m.group(1)}" if table else m.group(1)
        else:
            continue
        if (key == path or key.startswith(path + ".")) and len(path) > best_len:
            best, best_len = number, len(path)
    return message if best is None else f"{head}line {best}: {message[len(head):]}"
