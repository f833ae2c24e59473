"""What a test needs that the machine may lack: a missing component skips the test with what to
install, or fails it when ``ROBOTCTL_REQUIRE_COMPONENTS=1`` (CI sets it, so nothing CI should run
is skipped there)."""

from __future__ import annotations

import importlib
import os
from types import ModuleType

import pytest

REQUIRE_ENV = "ROBOTCTL_REQUIRE_COMPONENTS"


def missing(reason: str) -> None:
    """Skip with ``reason`` (e.g. "missing X; install with: ..."), or fail under CI."""
    if os.environ.get(REQUIRE_ENV) == "1":
        pytest.fail(f"{REQUIRE_ENV}=1 and {reason}")
    pytest.skip(reason)


def require(module: str, install: str) -> ModuleType:
    """Import ``module`` for a test module, or :func:`missing` naming ``install``."""
    try:
        return importlib.import_module(module)
    except ImportError:
        missing(f"missing the Python module {module}; install {install}")
        raise  # not reached: missing() raises
