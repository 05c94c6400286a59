"""A progress bar on stderr for tuning runs (only on a terminal), drawn by tqdm."""

from __future__ import annotations

import math
import os
import sys
import time
from typing import Any, TextIO

from tqdm import tqdm

#: width and height of the screen when the terminal does not say (a pty of size 0, a test)
FALLBACK_COLUMNS = 100
FALLBACK_LINES = 24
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
        self.min_interval = min_interval
        self.t0 = time.time()  # the clock of tqdm's elapsed time and ETA
        self._bar: tqdm | None = None  # made at the first batch: an early error leaves no bar

    def _make(self) -> tqdm:
        """The bar, its clock started when this listener was made (the first batch counts)."""
        bar = tqdm(
            total=self.total,
            file=self.stream,
            unit="eval",
            mininterval=self.min_interval,
            miniters=1,
            bar_format=BAR_FORMAT,
            leave=True,
            **_width(self.stream),
            delay=1e9,  # not drawn here: by the first update, once its clock is set
        )
        bar.start_t = bar.last_print_t = self.t0
        bar.delay = 0
        return bar

    def __call__(self, problem: Any) -> None:
        """Advance to ``problem.n_evals`` and show ``problem.best_cost`` (after a batch)."""
        if not self.enabled:
            return
        if self._bar is None:
            self._bar = self._make()
        best = float(problem.best_cost)
        self._bar.set_postfix_str(
            f"best {best:.6g}" if math.isfinite(best) else "best —", refresh=False
        )
        self._bar.update(max(0, int(problem.n_evals) - self._bar.n))

    def close(self) -> None:
        """Draw the final state and end the line (idempotent; nothing if nothing was drawn)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def _width(stream: TextIO) -> dict[str, Any]:
    """The width and height options of tqdm: the terminal's, or fallbacks where it has none.

    A pseudo-terminal may report a size of 0 × 0 (``script``, some CI runners); tqdm would then
    draw nothing at all (a bar at a row beyond the screen's height is hidden).
    """
    try:
        size = os.get_terminal_size(stream.fileno())
        columns, lines = size.columns, size.lines
    except (AttributeError, OSError, ValueError):  # no file descriptor (io.StringIO), closed
        columns = lines = 0
    opts: dict[str, Any] = {"dynamic_ncols": True} if columns > 0 else {"ncols": FALLBACK_COLUMNS}
    if lines <= 0:
        opts["nrows"] = FALLBACK_LINES
    return opts
