"""A line of progress for a task that takes more than a few seconds: a bar, what is done of
what, and the time left at the pace so far.

On a terminal the line is redrawn in place; to a file or a pipe a line is written each time
a tenth of the task is done (and at the end), so logs stay short."""

from __future__ import annotations

import math
import sys
import time
from typing import TextIO

from exo_protocol.units import duration_words


def bar_line(done: float, total: float, unit: str, elapsed_s: float, width: int = 24, note: str = "") -> str:
    """``[########----------------] 3/25 votes, 4 min 10 s left`` (the time left at the pace
    so far: ``elapsed_s / done`` per unit; "time left unknown" before anything is done)."""
    share = 0.0 if total <= 0 else min(1.0, max(0.0, done / total))
    filled = round(share * width)
    if done >= total:
        left = "done"
    elif done > 0 and elapsed_s > 0:
        left = f"{duration_words((total - done) * elapsed_s / done)} left"
    else:
        left = "time left unknown"
    count = f"{done:g}/{total:g} {unit}" if float(done).is_integer() and float(total).is_integer() else f"{done:.0f}/{total:.0f} {unit}"
    return f"[{'#' * filled}{'-' * (width - filled)}] {count}, {left}" + (f" · {note}" if note else "")


class ProgressBar:
    """Progress towards ``total`` ``unit`` (votes, m, messages), shown on ``stream`` (stderr)."""

    def __init__(self, total: float, unit: str, label: str = "", stream: TextIO | None = None) -> None:
        self.total, self.unit, self.label = total, unit, label
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.t0 = time.monotonic()
        self._shown = -math.inf  # the tenth of the task last written (not a terminal)
        self._last_draw = 0.0

    def update(self, done: float, note: str = "") -> None:
        """``done`` of ``total`` so far; ``note`` what goes on now."""
        now = time.monotonic()
        line = (f"{self.label} " if self.label else "") + bar_line(done, self.total, self.unit, now - self.t0, note=note)
        if self.tty:
            if now - self._last_draw >= 0.2 or done >= self.total:
                self.stream.write("\r" + line + "\033[K")
                self.stream.flush()
                self._last_draw = now
            return
        tenth = math.floor(10 * done / self.total) if self.total > 0 else 10
        if tenth > self._shown:
            self._shown = tenth
            self.stream.write(line + "\n")
            self.stream.flush()

    def close(self) -> None:
        """End the line on a terminal."""
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
