"""A progress bar on stderr for tuning runs (only on a terminal), drawn by tqdm."""

from __future__ import annotations

import math
import sys
from typing import Any, TextIO

from tqdm import tqdm

#: evaluations done of the budget, elapsed time, ETA, rate, then the postfix (best cost)
BAR_FORMAT = "{l_bar}{bar}| {n_fmt}/{total_fmt} evals [{elapsed}<{remaining}, {rate_fmt}{postfix}]"


class ProgressBar:
    """Listener of a `Problem`: evaluations, elapsed time, ETA and the best cost so far.

    Called as ``bar(problem)`` after each evaluated batch (it reads ``problem.n_evals`` and
    ``problem.best_cost``); `close` ends the line. Nothing is drawn unless ``stream`` is a
    terminal, so logs and pipes stay clean.

    Parameters
    ----------
    total : int
        The evaluation budget.
    stream : file, optional
        Where to draw (default: stderr).
    min_interval : float, optional
        Least time between two redraws, s (tqdm's ``mininterval``); the last state is always
        drawn by `close`.
    """

    def __init__(self, total: int, stream: TextIO | None = None, min_interval: float = 0.1) -> None:
        self.total = total
        self.stream = stream or sys.stderr
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self._bar: tqdm | None = None
        if self.enabled:
            self._bar = tqdm(
                total=total,
                file=self.stream,
                unit="eval",
                mininterval=min_interval,
                miniters=1,
                dynamic_ncols=True,
                bar_format=BAR_FORMAT,
                leave=True,
            )

    def __call__(self, problem: Any) -> None:
        """Advance to ``problem.n_evals`` and show ``problem.best_cost`` (after a batch)."""
        if self._bar is None:
            return
        best = float(problem.best_cost)
        self._bar.set_postfix_str(
            f"best {best:.6g}" if math.isfinite(best) else "best —", refresh=False
        )
        self._bar.update(max(0, int(problem.n_evals) - self._bar.n))

    def close(self) -> None:
        """Draw the final state and end the line (idempotent)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
