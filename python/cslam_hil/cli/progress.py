"""A one-line progress bar on stderr for long commands (redrawn in place on a terminal)."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class ProgressBar:
    """``update(done, total)`` redraws ``label [#####.....] 42 % …`` at most 10 times a second."""

    def __init__(self, label: str, stream: TextIO | None = None, width: int = 30) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self._last = 0.0
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._shown = -1

    def update(self, done: float, total: float, note: str = "") -> None:
        frac = 0.0 if total <= 0 else min(1.0, max(0.0, done / total))
        now = time.monotonic()
        if self._tty:
            if now - self._last < 0.1 and frac < 1.0:
                return
            self._last = now
            n = round(frac * self.width)
            bar = "#" * n + "." * (self.width - n)
            self.stream.write(f"\r{self.label} [{bar}] {100 * frac:5.1f} % {note}   ")
            self.stream.flush()
        else:
            # Not a terminal (CI logs): a line every 10 %.
            step = int(frac * 10)
            if step > self._shown:
                self._shown = step
                self.stream.write(f"{self.label}: {100 * frac:.0f} % {note}\n")
                self.stream.flush()

    def close(self) -> None:
        if self._tty:
            self.stream.write("\n")
            self.stream.flush()
