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
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from robotctl.errors import ConfigError
from robotctl.explore import ExploreConfig
from robotctl.learners.table import RasterConfig
from robotctl.learners.wirefit import WireFitConfig
from robotctl.loop import LoopConfig
from robotctl.tasks.centre import CentreConfig


@dataclass(frozen=True)
class RunConfig:
    """Everything a run can be configured with; one field per TOML table."""

    loop: LoopConfig = field(default_factory=LoopConfig)
    centre: CentreConfig = field(default_factory=CentreConfig)
    wirefit: WireFitConfig = field(default_factory=WireFitConfig)
    raster: RasterConfig = field(default_factory=RasterConfig)
    explore: ExploreConfig = field(default_factory=ExploreConfig)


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


def from_mapping(cls: type, data: Any, where: str) -> Any:
    """Build dataclass ``cls`` from a mapping, rejecting unknown keys and wrong types."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a table, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r}; known keys: {', '.join(fields)}")
    values = {}
    for name, value in data.items():
        kind = hints[name]
        if dataclasses.is_dataclass(kind):
            values[name] = from_mapping(kind, value, f"{where}.{name}")
        else:
            values[name] = _convert(value, kind, f"{where}.{name}")
    try:
        return cls(**values)
    except (ValueError, TypeError) as e:
        raise ConfigError(f"{where}: {e}") from e


def load_config(path: Path | None) -> RunConfig:
    """Read a run configuration file; ``None`` gives the defaults."""
    if path is None:
        return RunConfig()
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such configuration file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: cannot read: {e}") from e
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from e
    return from_mapping(RunConfig, data, str(path))
