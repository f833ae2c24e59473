"""The latency report of ``robotctl profile``: a :class:`~robotctl.profiling.profiler.ProfileResult`
as strict JSON data (:func:`report`, no NaN: null) and as one screen of text (:func:`table`),
with the acceptance figures it is judged by."""

from __future__ import annotations

import contextlib
import math
import os
import platform
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from robotctl.common.atomic_files import strict
from robotctl.loop.controller import STAGES
from robotctl.profiling.profiler import PHASES, ProfileResult

PERCENTILES = (50, 90, 95, 99, 99.9)
LOOP_RATIO_MAX = 1.25
"""Acceptance: busy ``loop`` p99 at most this times idle ``loop`` p99."""
SWAP_P99_MAX_US = 100.0
"""Acceptance: ``swap`` p99 at most this, us."""


def figures(samples: Sequence[float], unit: str = "ms") -> dict[str, float | int | None]:
    """p50/p90/p95/p99/p99.9, max and count of ``samples`` (seconds) in ``unit`` ("ms" or
    "us"); the figures are None when there are no samples."""
    scale = {"ms": 1e3, "us": 1e6}[unit]
    x = np.asarray([v for v in samples if math.isfinite(v)], dtype=float) * scale
    out: dict[str, float | int | None] = {}
    values = np.percentile(x, PERCENTILES) if len(x) else [None] * len(PERCENTILES)
    for p, v in zip(PERCENTILES, values, strict=True):
        out[f"p{p:g}_{unit}"] = None if v is None else round(float(v), 4)
    out[f"max_{unit}"] = round(float(x.max()), 4) if len(x) else None
    out["count"] = int(len(x))
    return out


def _phased(result: ProfileResult, pick: Any, unit: str = "ms") -> dict[str, Any]:
    """The busy figures at the top level, and both phases' under "idle" and "busy"."""
    by_phase = {p: figures(pick(result.phases[p]), unit) for p in PHASES}
    return {**by_phase["busy"], **by_phase}


def machine() -> dict[str, Any]:
    """The machine the figures were measured on: CPU model, cores, OS, Python."""
    cpu, os_name = platform.processor(), platform.platform()
    with contextlib.suppress(OSError):
        cpu = next((line.split(":", 1)[1].strip() for line in
                    Path("/proc/cpuinfo").read_text().splitlines()
                    if line.startswith("model name")), cpu)
    with contextlib.suppress(OSError):
        release = dict(line.split("=", 1) for line in
                       Path("/etc/os-release").read_text().splitlines() if "=" in line)
        os_name = release.get("PRETTY_NAME", os_name).strip('"')
    return {"cpu": cpu, "cores": os.cpu_count(), "os": os_name,
            "python": platform.python_version(), "gil_switch_interval_s": sys.getswitchinterval()}


def report(result: ProfileResult, **extra: Any) -> dict[str, Any]:
    """The profile as JSON data (see the module docstring); ``extra`` is merged in.

    Times are in ms, ``swap`` in us; each figure set has p50/p90/p95/p99/p99.9, max and count,
    the busy phase's at the top level and each phase's under ``idle`` and ``busy``.
    """
    present = [name for name in STAGES if any(name in s.stages for s in result.phases.values())]
    present += sorted({n for s in result.phases.values() for n in s.stages} - set(present))
    loop = {p: figures(result.phases[p].loop) for p in PHASES}
    ratio = _ratio(loop["busy"]["p99_ms"], loop["idle"]["p99_ms"])
    swap = _phased(result, lambda s: s.swap, "us")
    phases = {
        p: {"steps": s.steps, "counted": s.counted,
            "episodes": len(s.episodes), "offered": s.offered,
            "learned": s.accepted if p == "busy" else 0,
            "dropped": s.offered - s.accepted, "wall_s": round(s.wall_s, 3)}
        for p, s in result.phases.items()
    }
    phases["busy"]["learned"] = result.learned
    out = {
        **result.info,
        "machine": machine(),
        "phases": phases,
        "stages": {name: _phased(result, lambda s, n=name: s.stages.get(n, ()))
                   for name in present},
        "loop": {**loop, "p99_ratio": ratio},
        "motion": _phased(result, lambda s: s.motion),
        "sensing_age": _phased(result, lambda s: s.sensing_age),
        "swap": swap,
        "learner_update": {
            "count": len(result.updates),
            "learn": figures([u.learn_s for u in result.updates]),
            "publish": figures([u.publish_s for u in result.updates]),
        },
        "experiences_dropped": result.dropped,
        "acceptance": {
            "loop_p99_ratio": ratio, "loop_p99_ratio_max": LOOP_RATIO_MAX,
            "swap_p99_us": swap["p99_us"], "swap_p99_us_max": SWAP_P99_MAX_US,
            "met": (ratio is not None and ratio <= LOOP_RATIO_MAX and swap["p99_us"] is not None
                    and swap["p99_us"] <= SWAP_P99_MAX_US),
        },
        **extra,
    }
    return strict(out)


def _ratio(a: float | None, b: float | None) -> float | None:
    return round(a / b, 3) if a is not None and b else None


def table(data: dict[str, Any]) -> str:
    """One screen of text: every stage's p50/p90/p99/p99.9, idle then busy (from :func:`report`)."""
    def row(label: str, fig: dict[str, Any], unit: str = "ms") -> str:
        cells = []
        for phase in PHASES:
            f = fig[phase]
            cells += [_cell(f.get(f"p{p:g}_{unit}")) for p in (50, 90, 99, 99.9)]
        return f"{label:<15}" + " ".join(cells[:4]) + " |" + " ".join(cells[4:]) + f"  {unit}"

    idle, busy = data["phases"]["idle"], data["phases"]["busy"]
    moves = data["motion"]["p50_ms"]
    lines = [
        f"robotctl profile: {data['driver']}, {data['task']}, {data['learner']}, action "
        f"{'-' if moves is None else f'{moves:.4g}'} ms (p50) + settle "
        f"{1e3 * data['settle_time_s']:g} ms, "
        f"2 x {data['phase_s']:g} s" + (f" in {data['blocks']} blocks each"
                                        if data.get("blocks", 1) > 1 else ""),
        f"idle: {idle['steps']} steps, {idle['learned']} learned; busy: {busy['steps']} steps, "
        f"{busy['learned']} learned, {busy['dropped']} dropped",
        "",
        f"{'':<15}{'idle p50':>8} {'p90':>7} {'p99':>7} {'p99.9':>7} |"
        f"{'busy p50':>8} {'p90':>7} {'p99':>7} {'p99.9':>7}",
    ]
    lines += [row(name, fig) for name, fig in data["stages"].items()]
    lines.append(row("loop - action", data["loop"]))
    lines.append(row("sensing age", data["sensing_age"]))
    lines.append(row("swap", data["swap"], "us"))
    for name in ("learn", "publish"):
        f = data["learner_update"][name]
        lines.append(f"{'learner ' + name:<15}{'':>32}|" + " ".join(
            _cell(f.get(f"p{p:g}_ms")) for p in (50, 90, 99, 99.9)) + "  ms")
    a = data["acceptance"]
    ratio = "n/a" if a["loop_p99_ratio"] is None else f"{a['loop_p99_ratio']:.2f}"
    swap = "n/a" if a["swap_p99_us"] is None else f"{a['swap_p99_us']:.1f} us"
    lines += ["", f"loop p99 busy/idle {ratio} (<= {a['loop_p99_ratio_max']:g}); swap p99 {swap} "
              f"(<= {a['swap_p99_us_max']:g} us): {'met' if a['met'] else 'NOT met'}"]
    return "\n".join(lines)


def _cell(v: float | None) -> str:
    if v is None:
        return f"{'-':>7}"
    return f"{v:>7.3f}" if v < 100 else f"{v:>7.1f}"
