"""A progress bar on stderr for tuning runs (only on a terminal)."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class ProgressBar:
    """Listener of a `Problem`: evaluations, best cost so far and rate, redrawn in place.

    Parameters
    ----------
    total : int
        The evaluation budget.
    stream : file, optional
        Where to draw (stderr); nothing is drawn unless it is a terminal.
    """

    def __init__(self, total: int, stream: TextIO | None = None, min_interval: float = 0.1) -> None:
        self.total = total
        self.stream = stream or sys.stderr
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.perf_counter()
        self.last = 0.0
        self.min_interval = min_interval

    def __call__(self, problem) -> None:
        """Redraw after a batch (at most every ``min_interval`` seconds, and at the end)."""
        if not self.enabled:
            return
        now = time.perf_counter()
        done = problem.n_evals
        if now - self.last < self.min_interval and done < self.total:
            return
        self.last = now
        frac = done / self.total
        bar = "#" * int(30 * frac)
        rate = done / max(now - self.t0, 1e-9)
        self.stream.write(
            f"\r[{bar:<30}] {done}/{self.total} evals  best {problem.best_cost:.6g}  {rate:,.0f}/s"
        )
        self.stream.flush()

    def close(self) -> None:
        """End the line."""
        if self.enabled and self.last:
            self.stream.write("\n")
            self.stream.flush()
            self.last = 0.0
