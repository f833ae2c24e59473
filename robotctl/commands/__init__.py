"""One module per ``robotctl`` subcommand; see :mod:`robotctl.cli` for what each provides.

Shared here: :func:`check_out`, how every command checks a file it is asked to write.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from robotctl.errors import ConfigError


def _same_file(a: Path, b: Path) -> bool:
    try:
        if a.resolve() == b.resolve():
            return True
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def check_out(out: Path, inputs: Iterable[Path], option: str = "--out") -> None:
    """Refuse an output file that is one of ``inputs``, a folder, or in a folder that is missing.

    A missing folder is refused, not created: it is more often a typo than a wish.

    Raises:
        ConfigError: the message names ``option``, the file and the folder or input.
    """
    folder = out.parent
    if not folder.is_dir():
        what = "is not a folder" if folder.exists() else "does not exist (create it first)"
        raise ConfigError(f"{option} {out}: folder {folder} {what}")
    if out.is_dir():
        raise ConfigError(f"{option} {out}: is a folder; give a file name")
    for path in inputs:
        if _same_file(out, path):
            raise ConfigError(f"{option} {out}: is the input {path}; writing would overwrite it")
