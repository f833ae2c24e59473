"""What every bench prints about the machine it ran on: CPU, cores, memory, load, versions."""

from __future__ import annotations

import os
import platform
import subprocess
from pathlib import Path


def cpu_model() -> str:
    """The first ``model name`` of /proc/cpuinfo, else what ``platform`` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def memory_gib() -> float | None:
    """Total memory, GiB, from /proc/meminfo (None elsewhere)."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return int(line.split()[1]) / 2**20
    except (OSError, ValueError, IndexError):
        pass
    return None


def load() -> str:
    """The 1, 5 and 15 minute load averages, as ``uptime`` prints them."""
    return "load average {:.2f}, {:.2f}, {:.2f}".format(*os.getloadavg())



def deb_version(package: str) -> str:
    """The installed version of Debian ``package``, or "unknown version"."""
    try:
        out = subprocess.run(["dpkg-query", "-W", "-f=${Version}", package],
                             capture_output=True, text=True, timeout=10)
        return out.stdout.strip() or "unknown version"
    except (OSError, subprocess.SubprocessError):
        return "unknown version"


def describe(*extra: str) -> str:
    """One line: CPU model, cores, memory, OS, Python, ``extra`` (e.g. library versions), load."""
    mem = memory_gib()
    parts = [cpu_model(), f"{os.cpu_count()} cores"]
    if mem is not None:
        parts.append(f"{mem:.0f} GiB")
    parts += [f"{platform.system()} {platform.release()}",
              f"Python {platform.python_version()}", *extra, load()]
    return "machine: " + ", ".join(parts)
