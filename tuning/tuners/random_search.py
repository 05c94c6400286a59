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
        Candidates per `evaluate` call.
    """

    batch: int = 256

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
