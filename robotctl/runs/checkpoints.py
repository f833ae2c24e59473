"""A run directory's checkpoints: ``checkpoint.npz`` (the newest) and ``checkpoint.prev.npz``
(the one before, which a resume falls back to when the newest is unreadable)."""

from __future__ import annotations

import logging
import os
from pathlib import Path

from robotctl.common.atomic_files import read_extra
from robotctl.errors import CheckpointError
from robotctl.learners import load_checkpoint

log = logging.getLogger(__name__)

CHECKPOINT = "checkpoint.npz"
PREVIOUS_CHECKPOINT = "checkpoint.prev.npz"


def keep_previous(directory: Path) -> Path:
    """Make the current checkpoint in ``directory`` the previous one, before a new one is
    written; returns the path to write the new one to.

    The previous file becomes ``checkpoint.prev.npz`` through a hard link, so that at every
    instant ``checkpoint.npz`` exists and is complete (the new one replaces it atomically).
    """
    path, previous = Path(directory) / CHECKPOINT, Path(directory) / PREVIOUS_CHECKPOINT
    if path.exists():
        link = previous.with_name(f".{previous.name}.{os.getpid()}.link")
        link.unlink(missing_ok=True)
        os.link(path, link)
        os.replace(link, previous)
    return path


def latest_checkpoint(directory: Path) -> tuple[Path | None, int]:
    """The newest readable checkpoint in ``directory`` and the episodes it has learned.

    A corrupt or truncated ``checkpoint.npz`` is reported (a warning) and the previous one used;
    ``(None, 0)`` when there is none yet. CheckpointError when both are unreadable.
    """
    errors = []
    for name in (CHECKPOINT, PREVIOUS_CHECKPOINT):
        path = Path(directory) / name
        if not path.exists():
            continue
        try:
            episodes = int(read_extra(path).get("episodes", 0))
            load_checkpoint(path)
        except CheckpointError as e:
            log.warning("%s; trying the previous checkpoint", e)
            errors.append(str(e))
            continue
        return path, episodes
    if errors:
        raise CheckpointError(f"no usable checkpoint in {directory}: {'; '.join(errors)}")
    return None, 0
