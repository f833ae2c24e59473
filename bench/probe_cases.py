"""The cases of ``bench.probe``: every subcommand's options and config key, each with nonsense.

A :class:`Case` is one robotctl command line run in a fresh folder that holds the case's files.
Command cases mutate one option of a small valid *base* invocation (run once itself, as a control
that must succeed); config cases put one nonsense value under one key of a tiny valid config.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

from robotctl.cli import build_parser
from robotctl.runs.config import RunConfig

HUGE_INT = 2**63 - 1  # TOML's largest integer
BEYOND_64 = str(2**64 + 1)  # a seed or count beyond 64 bits, on the command line
DIR = object()  # a folder where a file is expected
JUNK = b"\x89\x00\xff junk \x00 not what was expected\n" * 4


@dataclass(frozen=True)
class Symlink:
    """A symbolic link to ``target`` (relative to the case folder; may dangle)."""
    target: str


@dataclass(frozen=True)
class Shared:
    """A copy of the shared fixture ``name`` (a run, recorded data, an evaluation)."""
    name: str


@dataclass
class Case:
    """One command line and what a clean outcome is.

    Attributes:
        group: what the counts are per: a subcommand, or ``config [table]``.
        name: what is wrong, e.g. ``--episodes=-1`` or ``loop.action_time_s=nan``.
        argv: robotctl's arguments (relative paths: the case runs in its own folder).
        names: the error line must contain one of these (the key, the option, the file).
        files: the case folder's contents before the run: path -> bytes/str, DIR,
            :class:`Symlink` or :class:`Shared`.
        control: a valid base invocation: clean means exit 0 within the time limit.
        peer: a fake control socket at ``peer.sock`` answering ``junk``, ``endless``, ``deep``
            (deeply nested JSON) or ``silent`` (never).
        keeps: files that must be unchanged afterwards (a planted symlink's target), or
            ``db:PATH``: a run store whose rows must all still be there.
        timeout_s: the time limit if longer than the probe's (a heavy base), s.
    """

    group: str
    name: str
    argv: list[str]
    names: tuple[str, ...] = ()
    files: dict[str, object] = field(default_factory=dict)
    control: bool = False
    peer: str | None = None
    keeps: tuple[str, ...] = ()
    timeout_s: float | None = None


# -- the tiny valid config every config case starts from ---------------------------------------
BASE_CONFIG: dict[str, dict] = {
    "run": {"episodes": 1, "eval_episodes": 0},
    "centre": {"steps_per_episode": 3},
    "corridor": {"steps_per_episode": 3},
    "obstacle": {"steps_per_episode": 3},
    "wall": {"steps_per_episode": 3},
    "wirefit": {"hidden": [8], "replay": 2},
    "upa": {"max_iterations": 20, "check_window": 10},
}
# which task and learner use a table's keys (flags, so that [run]'s own keys stay as written)
TABLE_FLAGS = {
    "raster": ["--learner", "raster"], "rbf": ["--task", "obstacle", "--learner", "rbf"],
    "obstacle": ["--task", "obstacle", "--learner", "rbf"],
    "wall": ["--task", "wall", "--learner", "rbf"],
    "upa": ["--task", "obstacle", "--learner", "rbf"],
    "corridor": ["--task", "corridor", "--learner", "tabular"],
    "tabular": ["--task", "corridor", "--learner", "tabular"],
}
DAEMON_CONFIG = {**BASE_CONFIG, "daemon": {"run_dir": "run", "socket": "ctl.sock"}}
# a valid reward table (dotted keys), so that one nonsense key is the only thing wrong
REWARD = {"reward.positive": "near < theta_plus", "reward.negative": "near > theta_minus",
          "reward.estimators": {"near": {"sensor": "ir", "kind": "maximum"}},
          "reward.parameters": {"theta_plus": 0.04, "theta_minus": 0.94}}
# seconds before a case of this group (or config table) counts as a hang, beyond --timeout
TIMEOUTS = {"experiment obstacle-avoidance": 40.0, "experiment wall-following": 25.0,
            "corridor": 15.0}
ZERO_OK = {"run.seed", "run.eval_episodes", "explore.decay_episodes", "wirefit.replay"}
FREE_TEXT = {"daemon.run_dir", "daemon.socket"}  # any string names a file


def toml_value(v: object) -> str:
    """``v`` as a TOML value (nan, inf and nested tables inline)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def toml(data: dict[str, dict]) -> str:
    """A TOML document of tables of key = value (a key may be dotted: ``state.goal``)."""
    out = []
    for table, keys in data.items():
        out.append(f"[{table}]")
        out += [f"{k} = {toml_value(v)}" for k, v in keys.items()]
        out.append("")
    return "\n".join(out)


def _leaves(cls: type, prefix: str = "") -> list[tuple[str, object]]:
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        kind = hints[f.name]
        if dataclasses.is_dataclass(kind):
            out += _leaves(kind, f"{prefix}{f.name}.")
        else:
            out.append((f"{prefix}{f.name}", kind))
    return out


def config_keys() -> list[tuple[str, object]]:
    """Every key of :class:`RunConfig` as (dotted name, annotation)."""
    return _leaves(RunConfig)


def _values(key: str, kind: object) -> list[tuple[str, object]]:
    """(label, value) nonsense for a key of annotation ``kind``."""
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if origin in (typing.Union, types.UnionType):
        kind = next(a for a in args if a is not type(None))
        origin, args = typing.get_origin(kind), typing.get_args(kind)
    if kind is bool:
        return [("'yes'", "yes"), ("1", 1)]
    if kind is int:
        out = [("-1", -1), ("1.5", 1.5), ("'x'", "x")]
        if key not in ZERO_OK:
            out.append(("0", 0))
        if key != "run.seed":
            out.append(("2^63-1", HUGE_INT))
        return out
    if kind is float:
        return [("nan", math.nan), ("inf", math.inf), ("1e300", 1e300), ("-1e300", -1e300),
                ("'x'", "x")]
    if kind is str:
        out = [("123", 123)]
        if key not in FREE_TEXT:
            out.append(("'no-such-thing'", "no-such-thing/\u2603"))
        return out
    if origin is tuple:
        inner = args[0]
        n = 1 if args[-1] is Ellipsis else len(args)
        out = [("'x'", "x")]
        if inner in (int, float):  # an empty list of strings (no masks, no goal) may be meant
            out.append(("[]", []))
        if inner is float:
            out += [("[nan...]", [math.nan] * n), ("[1e300...]", [1e300] * n)]
        elif inner is int:
            out += [("[-1...]", [-1] * n), ("[2^63-1...]", [HUGE_INT] * n)]
        return out
    if origin is dict:
        return [("'x'", "x"), ("{bogus}", {"bogus": "x"})]
    return [("'x'", "x")]


def config_cases() -> list[Case]:
    """Each config key with each nonsense value; an unknown key in every table; junk files."""
    cases = []
    tables = sorted({k.split(".")[0] for k, _ in config_keys()})
    for key, kind in config_keys():
        table, _, rest = key.partition(".")
        for label, value in _values(key, kind):
            base = DAEMON_CONFIG if table == "daemon" else BASE_CONFIG
            data = {t: dict(v) for t, v in base.items()}
            data.setdefault(table, {})[rest] = value
            if table == "upa":
                data["upa"].setdefault("dynamic", True)
            if rest.startswith("reward.") and rest != "reward.estimators":
                data[table].update(REWARD)  # the rest of a valid reward table
                data[table][rest] = value
            names = (rest.split(".")[-1], *([value] if isinstance(value, str) else []))
            cases.append(_config_case(table, f"{key}={label}", data, names))
    for table in tables:
        data = {t: dict(v) for t, v in BASE_CONFIG.items()}
        data.setdefault(table, {})["bogus_key"] = 1
        cases.append(_config_case(table, f"{table}.bogus_key", data, ("bogus_key",)))
    data = {**BASE_CONFIG, "bogus_table": {"x": 1}}
    cases.append(_config_case("run", "[bogus_table]", data, ("bogus_table",)))
    return cases


def _config_case(table: str, name: str, data: dict, names: tuple[str, ...]) -> Case:
    if table == "daemon":
        argv = ["run", "--config", "c.toml"]
    else:
        argv = ["sim", "--config", "c.toml", "--out", "out", *TABLE_FLAGS.get(table, [])]
    return Case(f"config [{table}]", name, argv, names, {"c.toml": toml(data)},
                timeout_s=TIMEOUTS.get(table))


# -- the commands ------------------------------------------------------------------------------
TINY = toml(BASE_CONFIG)
DAEMON = toml(DAEMON_CONFIG)
# a run of 8 short realtime episodes, stopped after 2 by the probe: the one to resume
STOPPED = toml({**BASE_CONFIG, "run": {"episodes": 8, "eval_episodes": 0, "clock": "realtime"},
                "loop": {"action_time_s": 0.05},
                "daemon": {"run_dir": "daemon-run", "socket": "ctl.sock"}})


def _image() -> bytes:
    """A 48 x 32 grey PNG with a red square at (8, 8)-(24, 24): calibrate's sample."""
    import cv2
    import numpy as np

    img = np.full((32, 48, 3), 128, np.uint8)
    img[8:24, 8:24] = (30, 30, 220)
    return cv2.imencode(".png", img)[1].tobytes()


# each command's valid base invocation (None: no base that ends by itself) and its files
BASES: dict[str, tuple[list[str] | None, dict[str, object]]] = {
    "sim": (["sim", "--config", "c.toml", "--out", "out"], {"c.toml": TINY}),
    "run": (["run", "--config", "c.toml"], {"c.toml": DAEMON}),
    "ctl": (None, {}),
    "view": (None, {}),
    "profile": (["profile", "--seconds", "2", "--json", "p.json"], {}),
    "calibrate": (["calibrate", "--image", "img.png", "--rect", "red=8,8,16,16", "--out",
                   "c.npz"], {"img.png": _image()}),
    "plot value": (["plot", "value", "--checkpoint", "run/checkpoint.npz", "--state", "0.3,0.6",
                    "--out", "q.png"], {"run": Shared("run")}),
    "plot curve": (["plot", "curve", "run/summary.json", "--out", "c.png"],
                   {"run": Shared("run")}),
    "plot errors": (["plot", "errors", "eval.json", "--out", "e.png"],
                    {"eval.json": Shared("eval.json")}),
    "drive": (["drive", "--driver", "sim://centre?seed=0", "--left", "0.2", "--right", "0.2",
               "--seconds", "0.3"], {}),
    "sensors": (["sensors", "--driver", "sim://centre?seed=0", "--seconds", "0.3"], {}),
    "record": (["record", "--samples", "20", "--seed", "0", "--out", "rec"], {}),
    "evaluate": (["evaluate", "--data", "data", "--learner", "raster", "--repeats", "2",
                  "--workers", "1", "--json", "e.json"], {"data": Shared("data")}),
    "tune": (["tune", "--data", "data", "--learner", "raster", "--iterations", "2", "--repeats",
              "2", "--workers", "1", "--json", "t.json"], {"data": Shared("data")}),
    "tune-rf": (["tune-rf", "--task", "obstacle", "--iterations", "30", "--check-window", "20",
                 "--measure", "20", "--json", "rf.json"], {}),
    "teleop": (None, {}),
    "experiment corridor": (["experiment", "corridor", "--alphas", "0.5", "--runs", "1",
                             "--episodes", "1", "--p-supervisor", "0.5", "--workers", "1",
                             "--json", "c.json"], {}),
    "experiment wall-following": (["experiment", "wall-following", "--runs", "1", "--episodes",
                                   "1", "--workers", "1", "--json", "w.json"], {}),
    "experiment obstacle-avoidance": (["experiment", "obstacle-avoidance", "--runs", "1",
                                       "--episodes", "1", "--workers", "1", "--json", "o.json"],
                                      {}),
    "experiment arm-bounds": (["experiment", "arm-bounds", "--moves", "20", "--test-moves", "20",
                               "--workers", "1", "--json", "a.json"], {}),
}
# where a command has no base, the options a variant needs besides the one it breaks
MINIMAL = {
    "ctl": ["ctl", "status", "--socket", "no.sock"],
    "view": ["view", "--socket", "no.sock", "--port", "0"],
    "teleop": ["teleop", "--driver", "sim://corridor?seed=0", "--record", "s.json"],
}
ZERO_OK_OPTIONS = {"--seed", "--eval-episodes", "--port", "--measure", "--min-pixels"}
NEGATIVE = {"--left": "-1.5", "--right": "-1.5"}  # -1 is full speed backwards
ZERO_BAD_FLOATS = {"--timeout", "--rate", "--t0", "--t-end", "--step", "--action-time"}
# free-text options: nonsense of their own
TEXT = {
    "--driver": ["nonsense://x", "sim://centre?bogus=1", "sim://centre?seed=-1"],
    "--bind": ["999.1.1.1", "not a host"],
    "--alphas": ["x", "nan", "-1", ""], "--p-supervisor": ["2", "nan"],
    "--targets": ["nan,0.2", "1", "0.9,0.9"], "--state": ["x", "nan,0.5", "0.5"],
    "--size": ["x", "0x0", "-2x4"], "--rect": ["red=x", "red=0,0,-5,-5", "red=0,0,1e9,1e9"],
    "--mask": ["red=missing.png", "red=."], "--scheduler": ["nonsense"],
}
INPUTS = {"--config", "--rf-params", "--data", "--params", "--checkpoint", "--supervisor",
          "--image", "summaries", "results"}
OUTPUTS = {"--out", "--json", "--png", "--plot", "--record"}
RUN_DIRS = {"sim", "record", "teleop", "experiment wall-following",
            "experiment obstacle-avoidance"}


def _commands() -> dict[str, argparse.ArgumentParser]:
    out: dict[str, argparse.ArgumentParser] = {}

    def walk(p: argparse.ArgumentParser, name: str) -> None:
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                for n, sp in a.choices.items():
                    if any(isinstance(x, argparse._SubParsersAction) for x in sp._actions):
                        walk(sp, f"{name} {n}".strip())
                    else:
                        out[f"{name} {n}".strip()] = sp
    walk(build_parser(), "")
    return out


def _with(argv: list[str], option: str, value: str) -> list[str]:
    """``argv`` with ``option``'s value replaced by (or appended as) ``value``."""
    argv = list(argv)
    if option in argv:
        argv[argv.index(option) + 1] = value
        return argv
    return [*argv, option, value]


def _positional(argv: list[str], value: str, command: str) -> list[str]:
    """``argv`` with its first positional (after the command words) replaced by ``value``."""
    words = len(command.split())
    return [*argv[:words], value, *argv[words + 1:]]


def command_cases() -> list[Case]:
    """Every option of every subcommand with nonsense; each base once as a control."""
    cases = []
    for command, parser in _commands().items():
        base, files = BASES[command]
        if base is not None:
            cases.append(Case(command, "base (must succeed)", base, files=files, control=True,
                              timeout_s=TIMEOUTS.get(command)))
        argv0 = base if base is not None else MINIMAL[command]
        for action in parser._actions:
            if isinstance(action, argparse._HelpAction) or action.nargs == 0:
                continue
            option = action.option_strings[-1] if action.option_strings else action.dest
            names = (option, option.lstrip("-"), option.lstrip("-").replace("-", "_"))

            case = functools.partial(_variant, command, argv0, files, option, names,
                                     not action.option_strings)
            if action.choices is not None:
                cases.append(case("'bogus'", "bogus"))
                continue
            if action.type is int:
                values = [NEGATIVE.get(option, "-1"), BEYOND_64, "x"]
                if option not in ZERO_OK_OPTIONS:
                    values.append("0")
                cases += [case(v, v) for v in values]
            elif action.type is float:
                values = ["nan", "inf", "1e300", NEGATIVE.get(option, "-1"), "x"]
                if option in ZERO_BAD_FLOATS:
                    values.append("0")
                cases += [case(v, v) for v in values]
            elif option in INPUTS or (command == "ctl" and option == "--socket"):
                cases += _path_inputs(case, empty_ok=option in ("--config", "--params"))
            elif option in ("--out", "--learn") and command in RUN_DIRS:  # a file is nonsense
                cases += [case("a file", "afile", {"afile": "text"}),
                          case("under a file", "afile/x", {"afile": "text"})]
            elif option in OUTPUTS:
                cases += [case("a folder", "taken", {"taken": DIR}),
                          case("under a file", "afile/x", {"afile": "text"})]
            elif option in TEXT:
                cases += [case(repr(v), v) for v in TEXT[option]]
    return cases


def _variant(command: str, argv0: list[str], files: dict, option: str, names: tuple,
             positional: bool, label: str, value: str, extra: dict | None = None) -> Case:
    """``argv0`` with ``option`` (or its positional) set to ``value``; ``extra`` files."""
    argv = _positional(argv0, value, command) if positional else _with(argv0, option, value)
    return Case(command, f"{option}={label}", argv, (*names, value) if value else names,
                {**files, **(extra or {})}, timeout_s=TIMEOUTS.get(command))


def _path_inputs(case, *, empty_ok: bool) -> list[Case]:
    """A missing file, a folder, an empty file (unless that means the defaults), junk, a
    dangling symlink and a symlink loop."""
    empty = [] if empty_ok else [case("empty", "empty.file", {"empty.file": b""})]
    return [case("missing", "missing.file"), case("a folder", "adir", {"adir": DIR}), *empty,
            case("junk", "junk.file", {"junk.file": JUNK}),
            case("dangling symlink", "dangling", {"dangling": Symlink("nowhere")}),
            case("symlink loop", "loop", {"loop": Symlink("loop")})]


def fault_cases() -> list[Case]:
    """Faults that are not one option: fake peers, planted symlinks, a run without checkpoints."""
    cases = []
    for peer in ("junk", "endless", "deep", "silent"):
        cases.append(Case("ctl", f"peer answers {peer}", ["ctl", "status", "--socket",
                                                           "peer.sock", "--timeout", "1"],
                          ("peer.sock", "control socket", "--timeout", "answer", "reply"),
                          peer=peer))
    cases.append(Case("ctl", "socket is a regular file", ["ctl", "status", "--socket", "f.sock"],
                      ("f.sock",), {"f.sock": "not a socket"}))
    for planted in (".lock", "learning_curve.png", "summary.json", "checkpoint.npz"):
        cases.append(Case("sim", f"planted symlink out/{planted} (--force)",
                          ["sim", "--config", "c.toml", "--out", "out", "--force"],
                          ("out",), {"c.toml": TINY, "out": Shared("run"), "victim": "precious",
                                     f"out/{planted}": Symlink("../victim")},
                          keeps=("victim",)))
    cases.append(Case("sim", "--resume of a stopped run whose checkpoints are gone",
                      ["sim", "--out", "out", "--resume"], ("checkpoint",),
                      {"out": Shared("part-run"), "out/checkpoint.npz": None,
                       "out/checkpoint.prev.npz": None}, keeps=("db:out/run.db",)))
    cases.append(Case("run", "a stopped daemon run whose checkpoints are gone, resumed",
                      ["run", "--config", "c.toml"], ("checkpoint",),
                      {"c.toml": STOPPED, "daemon-run": Shared("daemon-run"),
                       "daemon-run/checkpoint.npz": None, "daemon-run/checkpoint.prev.npz": None},
                      keeps=("db:daemon-run/run.db",)))
    cases.append(Case("sim", "--force with a config that fails validation",
                      ["sim", "--config", "bad.toml", "--out", "out", "--force"], ("bad.toml",),
                      {"bad.toml": "[loop]\naction_time_s = 0\n", "out": Shared("run")},
                      keeps=("db:out/run.db",)))
    cases.append(Case("teleop", "stdin is not a terminal", MINIMAL["teleop"],
                      ("terminal", "tty")))
    return cases


def all_cases() -> list[Case]:
    return command_cases() + config_cases() + fault_cases()


def shared_fixtures() -> list[tuple[str, list[str], int]]:
    """(name, argv, stop) run once, in order, in the shared folder: what :class:`Shared` copies;
    ``stop`` > 0: SIGTERM once the run's store holds that many episodes (a stopped run)."""
    return [("run", ["sim", "--config", "c.toml", "--out", "run", "--episodes", "2"], 0),
            ("part-run", ["sim", "--config", "stopped.toml", "--out", "part-run"], 2),
            ("daemon-run", ["run", "--config", "stopped.toml"], 2),
            ("data", ["record", "--samples", "60", "--seed", "0", "--out", "data"], 0),
            ("eval.json", ["evaluate", "--data", "data", "--learner", "raster", "--repeats", "2",
                           "--workers", "1", "--json", "eval.json"], 0)]


def as_json(case: Case) -> dict:
    return {"group": case.group, "name": case.name, "argv": case.argv, "control": case.control}


def write_files(case: Case, work: Path, shared: Path) -> None:
    """Lay the case's files out in ``work`` (None deletes a file a copied fixture brought)."""
    import shutil

    for rel, what in case.files.items():
        path = work / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        if what is None:
            path.unlink(missing_ok=True)
        elif what is DIR:
            path.mkdir(exist_ok=True)
        elif isinstance(what, Symlink):
            if path.exists() or path.is_symlink():
                path.unlink()
            path.symlink_to(what.target)
        elif isinstance(what, Shared):
            src = shared / what.name
            if src.is_dir():
                shutil.copytree(src, path, symlinks=True,
                                ignore=shutil.ignore_patterns("*.sock", ".lock"))
            else:
                shutil.copy2(src, path)
        elif isinstance(what, bytes):
            path.write_bytes(what)
        else:
            path.write_text(str(what))
