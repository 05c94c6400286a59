"""Uniform random search in the bounds: the baseline every tuner must beat."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tuning.controllers import Gains
from tuning.errors import ConfigError
from tuning.tuners._base import register_tuner


@register_tuner("random")
@dataclass(frozen=True)
class RandomSearch:
    """Uniform random search in the bounds (Kc log-uniform by default), in batches.

    Parameters
    ----------
    batch : int
        Candidates per `evaluate` call. The draws do not depend on it (one stream, drawn in
        order), only the checkpoints' spacing and the overhead per call do: 1,024 rather
        than 256 made ``tuning tune configs/paper.toml --tuner random --budget 20000`` 1.35×
        as fast on two processes (1.81 s against 2.44 s; each batch splits into one chunk per
        process and waits for the slowest) and 1.13× on one.
    """

    batch: int = 1024

    def __post_init__(self) -> None:
        if not (isinstance(self.batch, int) and self.batch >= 1):
            raise ConfigError(f"random: batch must be an integer >= 1 (got {self.batch!r})")

    def tune(self, problem, rng: np.random.Generator) -> Gains:
        """Draw and score batches until the budget is spent."""
        while not problem.exhausted:
            n = min(self.batch, problem.remaining)
            problem.evaluate(problem.bounds.from_unit(rng.random((n, 3))))
        gains, _ = problem.best()
        return gains
