"""A one-line progress bar for long jobs (a plain line per update when not on a terminal)."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """Shows ``done/total``, a bar, the elapsed time and an estimate of the rest."""

    def __init__(self, total: int, label: str, stream: TextIO | None = None) -> None:
        self.total, self.label = total, label
        self.stream = stream if stream is not None else sys.stderr
        self.start = time.monotonic()
        self.tty = self.stream.isatty()

    def update(self, done: int, text: str = "") -> None:
        elapsed = time.monotonic() - self.start
        eta = elapsed / done * (self.total - done) if done else 0.0
        filled = round(20 * done / self.total) if self.total else 20
        line = (
            f"{self.label} [{'#' * filled}{'.' * (20 - filled)}] {done}/{self.total} "
            f"{elapsed:5.1f}s eta {eta:5.1f}s {text}"
        )
        if self.tty:
            self.stream.write("\r\x1b[K" + line + ("\n" if done == self.total else ""))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()
