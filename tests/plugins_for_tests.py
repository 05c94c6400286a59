"""Plugins used by the tests, importable as ``plugins_for_tests:NAME``."""

import numpy as np

from tuning.controllers import Gains


def overshoot_then_ise(response):
    """Overshoot (%) first, ISE as a tie-breaker: a different optimum than ISE alone."""
    return response["overshoot"] + 1e3 * response["ise"]


overshoot_then_ise.trajectories = False


def wrong_shape(response):
    """Returns one number for the whole batch: an error."""
    return np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0])[: response.size + 1]


def nan_cost(response):
    """Returns NaN: an error."""
    return np.full(response.size, np.nan)


class CenterTuner:
    """A plugin tuner: scores the centre of the unit cube, then a few random points."""

    def tune(self, problem, rng):
        problem.evaluate(problem.bounds.from_unit(np.full((1, 3), 0.5)))
        while not problem.exhausted:
            problem.evaluate(problem.bounds.from_unit(rng.random((min(5, problem.remaining), 3))))
        return problem.best()[0]


def function_tuner(problem, rng):
    """A plugin tuner written as a function."""
    problem.evaluate(problem.bounds.from_unit(rng.random((min(4, problem.remaining), 3))))
    g, _ = problem.best()
    return Gains(g.kc, g.ti, g.td)


this_is_not_callable = 42


def nan_for_slow_loops(response):
    """ISE, but NaN where the overshoot exceeds 100 % (some candidates only)."""
    c = response["ise"].copy()
    c[response["overshoot"] > 100] = np.nan
    return c


def raises_for_large_gain(response):
    """ISE, but raises for a batch holding an overshoot above 100 %."""
    if np.any(response["overshoot"] > 100):
        raise ValueError("overshoot too large to score")
    return response["ise"]


def slow_ise(response):
    """ISE, after a second's sleep per batch: a run that a signal must stop mid-objective."""
    import time

    time.sleep(1.0)
    return response["ise"]


slow_ise.trajectories = False


def exits(response):
    """Calls sys.exit(0) instead of returning costs."""
    import sys

    sys.exit(0)
