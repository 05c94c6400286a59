"""Conformance check that every tuner, built-in or plugin, must pass.

>>> from tuning.testing import check_tuner
>>> check_tuner(MyTuner())          # raises AssertionError with what is wrong

It runs the tuner three times on a small, fast problem (the paper's loop, a 30 s set-point
step, ISE) and checks that it respects the budget (counted by the Problem), proposes only
gains inside the bounds, returns gains inside the bounds, and gives the same result for the
same seed, in-process and with ``n_jobs = 2`` worker processes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tuning.loop import Loop
from tuning.objectives import OBJECTIVES
from tuning.plant import QuarterCar
from tuning.problem import Problem
from tuning.result import Result
from tuning.run import bounds_for, run_tuner
from tuning.scenario import Scenario
from tuning.signals import constant


def small_problem(budget: int, n_jobs: int = 1) -> Problem:
    """The paper's loop on a 30 s step of 0.05 m (dt = 0.01 s), ISE, default bounds."""
    loop = Loop(QuarterCar().linear_plant(), 10.0, 30.0)
    scenario = Scenario("check", 30.0, 0.01, setpoint=constant(0.05))
    # min_chunk = 8: batches are really split over the workers when n_jobs = 2
    return Problem(
        loop, scenario, OBJECTIVES.get("ise"), bounds_for(loop), budget, n_jobs=n_jobs, min_chunk=8
    )


@dataclass(frozen=True)
class Report:
    """What the check saw: the three results."""

    serial: Result
    again: Result
    parallel: Result


def check_tuner(tuner, budget: int = 96, seed: int = 3) -> Report:
    """Run the conformance check on ``tuner`` (an instance with ``tune(problem, rng)``).

    Raises
    ------
    AssertionError
        Naming the first property that does not hold.
    """
    runs = []
    for n_jobs in (1, 1, 2):
        problem = small_problem(budget, n_jobs)
        result = run_tuner(tuner, problem, seed)
        name = getattr(tuner, "name", type(tuner).__name__)
        assert 1 <= problem.n_evals <= budget, (
            f"{name}: {problem.n_evals} evaluations for a budget of {budget}"
        )
        assert result.n_evals == problem.n_evals
        assert problem.n_out_of_bounds == 0, (
            f"{name}: proposed {problem.n_out_of_bounds} candidates outside the bounds"
        )
        assert problem.bounds.contains(result.gains.as_row()[None])[0], (
            f"{name}: returned gains {result.gains} outside the bounds"
        )
        assert np.isfinite(result.cost), f"{name}: returned gains it never evaluated"
        runs.append(result)
    a, b, c = runs
    for other, how in ((b, "a second run"), (c, "n_jobs = 2")):
        assert other.gains == a.gains, (
            f"{name}: same seed, other gains with {how}: {other.gains} != {a.gains}"
        )
        assert other.cost == a.cost, f"{name}: same seed, other cost with {how}"
        assert other.history["K"] == a.history["K"], f"{name}: same seed, other history with {how}"
    return Report(a, b, c)
