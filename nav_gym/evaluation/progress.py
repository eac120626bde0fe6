"""Progress of a long loop on stderr: a live bar on a terminal, plain lines in a log file.

A rich progress bar redraws one line with control characters, which a log file (``nav-gym
evaluate ... 2> log``, a batch job) records as noise or not at all. When stderr is not a
terminal, :class:`Progress` prints a plain line instead every ``1 / LINES`` of the work and at
the end: done / total, elapsed time and the time left at the rate so far.
"""

from __future__ import annotations

import sys
import time
from typing import IO

__all__ = ["Progress", "LINES"]

LINES = 20
"""Plain lines printed over a whole run (one every 5 %), plus the last."""


class Progress:
    """Counts finished items out of ``total`` (``done`` of them finished before this run started)."""

    def __init__(self, total: int, description: str, done: int = 0, enabled: bool = True,
                 stream: IO[str] | None = None) -> None:
        self.total, self.done, self.description = int(total), int(done), description
        self.enabled = enabled and total > 0
        self.stream = stream if stream is not None else sys.stderr
        self._start = time.perf_counter()
        self._first = self.done
        self._every = max(1, self.total // LINES)
        self._bar = None
        if self.enabled and getattr(self.stream, "isatty", lambda: False)():
            from rich.console import Console
            from rich.progress import (BarColumn, MofNCompleteColumn, Progress as Bar, TextColumn,
                                       TimeElapsedColumn, TimeRemainingColumn)

            self._bar = Bar(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                            TimeRemainingColumn(), console=Console(file=self.stream))
            self._bar.add_task(description, total=self.total, completed=self.done)
            self._bar.start()
        elif self.enabled and self.done:
            self._line()

    def _line(self) -> None:
        elapsed = time.perf_counter() - self._start
        new = self.done - self._first
        left = f", about {elapsed / new * (self.total - self.done):.0f} s left" if new and self.done < self.total else ""
        print(f"{self.description}: {self.done}/{self.total} ({100 * self.done / self.total:.0f} %), "
              f"{elapsed:.0f} s{left}", file=self.stream, flush=True)

    def advance(self) -> None:
        """Counts one more finished item."""
        self.done += 1
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.advance(self._bar.task_ids[0])
        elif self.done % self._every == 0 or self.done == self.total:
            self._line()

    def close(self) -> None:
        """Stops the live bar (plain lines need nothing)."""
        if self._bar is not None:
            self._bar.stop()
            self._bar = None
