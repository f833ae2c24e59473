"""Session set-up shared by every test module.

Under pytest-xdist (``-n N``) each worker gets its own system temporary directory, so a test
that checks what the code leaves there (the Thymio driver's ``robotctl-*.aesl`` scripts) sees
only its own worker's files. Run without xdist, nothing changes.
"""

from __future__ import annotations

import os
import tempfile

import pytest


def pytest_configure(config: pytest.Config) -> None:
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if worker:
        path = os.path.join(tempfile.gettempdir(), f"robotctl-{worker}")
        os.makedirs(path, exist_ok=True)
        os.environ["TMPDIR"] = path
        tempfile.tempdir = None  # gettempdir() reads TMPDIR again
