"""The Problem: the only door a tuner has to the loop.

A `Problem` holds the bounds of the search, the scenario, the objective and the evaluation
budget. ``evaluate(K)`` scores a whole batch of candidate gains by simulating the closed loop
(split over ``n_jobs`` worker processes), counts every evaluation itself and keeps the history.

What happens around a batch (answering it from a checkpoint on resume, writing it to one,
drawing a progress bar) is not the Problem's business: it tells its `Recorder` objects, and
asks them whether a batch is already recorded.
"""

from __future__ import annotations

import signal
import sys
import time
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from joblib.externals.loky.process_executor import TerminatedWorkerError
from numpy.typing import NDArray

from tuning.constraints import HUGE_VIOLATION, Constraint, total_violation
from tuning.controllers import PID, Gains
from tuning.criteria import RIDE
from tuning.errors import ConfigError
from tuning.loop import Loop
from tuning.objectives import MultiObjective, Objective, n_objectives
from tuning.robustness import KEYS as ROBUSTNESS_KEYS
from tuning.scenario import Scenario
from tuning.simulation import simulate

Array = NDArray[np.float64]

#: the finite cost given to an unstable or non-finite candidate
PENALTY = 1e10

#: most bytes of trajectories held at once for an objective that reads them (y and u)
TRAJECTORY_BYTES = 256 << 20


@dataclass(frozen=True)
class Spread:
    """A spread of plants to tune over: a loop per variant and how their costs aggregate.

    Parameters
    ----------
    loops : tuple of Loop
        One loop per variant, the nominal first (`tuning.uncertainty.Uncertainty.variants`).
    uncertainty : tuning.uncertainty.Uncertainty
        The ranges, the sampling and the aggregation (worst case, mean, quantile).
    variants : tuple of dict
        The parameters of each variant, for reports.
    """

    loops: tuple[Loop, ...]
    uncertainty: Any
    variants: tuple[dict[str, float], ...] = ()


#: the criteria `tuning.covariance.quadratic_criteria` gives in closed form
CLOSED_FORM = ("ise", "itse")


def _closed_form(problem: Problem) -> bool:
    """Whether ``[tuning] integrals = "exact"`` can score the problem without simulating.

    Its objectives and constraints must read only ISE, ITSE (and robustness criteria), on a
    linear loop (no limits, no dead time, a continuous PID) without measurement noise; a
    ConfigError saying which does not hold otherwise.
    """
    from tuning.simulation import sampled

    obj = problem.objective
    parts = getattr(obj, "objectives", (obj,))
    names: set[str] = set()
    for o in parts:
        names |= set(o.params.get("weights", {})) if o.name == "weighted" else {o.name}
    names |= {c.name for c in problem.constraints}
    allowed = set(CLOSED_FORM) | set(ROBUSTNESS_KEYS)
    why = None
    if not names <= allowed or any(o.trajectories for o in parts):
        why = f"it reads {', '.join(sorted(names - allowed)) or 'trajectories'}, not only ISE/ITSE"
    elif sampled(problem.loop, problem.structure):
        why = "the loop has limits or dead time, or the PID a sample time"
    elif problem.scenario.has_noise:
        why = f"scenario {problem.scenario.name!r} has measurement noise"
    if why is not None:
        raise ConfigError(
            f'[tuning] integrals = "exact" computes ISE and ITSE in closed form; here {why}: '
            'use integrals = "samples"'
        )
    return True


def _closed_form_response(loop: Loop, problem: Problem, K: Array):
    """A `Response` with the exact ISE and ITSE of a batch (`tuning.covariance`)."""
    from tuning.covariance import quadratic_criteria
    from tuning.simulation import Response, batches

    S = K.shape[0]
    crit = {k: np.full(S, np.inf) for k in CLOSED_FORM}
    with np.errstate(over="ignore", invalid="ignore"):
        for idx, batch in batches(loop, problem.structure, K):
            got = quadratic_criteria(batch, problem.scenario)
            for k in CLOSED_FORM:
                crit[k][idx] = got[k]
    stable = np.all(np.isfinite(np.stack([crit[k] for k in CLOSED_FORM])), axis=0)
    sc = problem.scenario
    w = sc.inputs()
    return Response(t=sc.time(), r=sc.reference(), road=w[:, 1], stable=stable, criteria=crit)


def _exact_ride(problem: Problem) -> bool:
    """Whether a problem's objective and constraints need only the exact RMS of `tuning.ride`.

    Then no candidate needs simulating: a built-in ride objective on RMS criteria (comfort,
    road-holding, travel) or a weighted sum of them (and of robustness criteria), constraints
    on the same, and an ISO 8608 road under a linear loop (`tuning.ride.stationary_applies`).
    """
    from tuning import ride

    obj = problem.objective
    keys = {"comfort": {"comfort"}, "road-holding": {"tyre_load_rms"}, "travel": {"travel_rms"}}
    if isinstance(obj, MultiObjective):
        # several objectives: each must read only RMS ride criteria (a criterion objective
        # reads the criterion of its own name)
        names: set[str] = set()
        for o in obj.objectives:
            got = keys.get(o.name) or (
                set(o.params.get("weights", {})) if o.name == "weighted" else set()
            )
            got = got or ({o.name} if o.name in RIDE + ROBUSTNESS_KEYS else set())
            if not got:
                return False
            names |= got
    else:
        names = keys.get(obj.name) or (
            set(obj.params.get("weights", {})) if obj.name == "weighted" else set()
        )
    names |= {c.name for c in problem.constraints}
    return (
        ride.rms_only(names)
        and not obj.trajectories
        and ride.stationary_applies(problem.loop, problem.scenario, problem.structure)
    )


#: the signals that stop a run (`tuning.session`): held back while a batch is recorded
_STOPPING = {signal.SIGINT, signal.SIGTERM}


@contextmanager
def _signals_held() -> Iterator[None]:
    """SIGINT and SIGTERM held back in this thread for the block (POSIX), delivered after.

    A run stopped by a signal reports the best of its history (`tuning.session`); a signal
    that interrupted the recording of a batch between its history and its best would leave
    a history with a better candidate than the best reported (seen once in seven stopped
    runs). Where threads cannot hold signals back (Windows), the block runs as it is.
    """
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, _STOPPING)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _is_worker_death(exc: BaseException) -> bool:
    """True for the exceptions that mean a worker process died (forked, loky's, Dask's)."""
    if isinstance(exc, TerminatedWorkerError | BrokenProcessPool):
        return True
    if "distributed" in sys.modules:  # only a Dask run can have raised Dask's
        from distributed.scheduler import KilledWorker

        return isinstance(exc, KilledWorker)
    return False


class WorkerError(RuntimeError):
    """A worker process died twice on the same batch: the run stops, its checkpoint intact."""


class Recorder(Protocol):
    """What a `Problem` asks and tells about each batch: a checkpoint, a progress bar.

    A Problem holds any number of recorders, in order. Before it simulates a batch it asks
    each one in turn for a recorded answer (`replayed`); the first that has one answers
    the batch instead of the simulator, and the others are not asked. After every batch,
    answered or simulated, it tells every recorder (`record`).
    """

    def replayed(self, K: Array) -> tuple[Array, NDArray[np.bool_], list[str]] | None:
        """The recorded answer for the batch of gains ``K`` (S, 3), or None to simulate it.

        Returns
        -------
        (costs, penalised, reasons[, violation[, all_costs]]) or None
            Costs (S,) in the objective's unit (the first objective's of several), whether
            each candidate was penalised (S,), and why ("" where it was not), and optionally
            the constraints' violations (S,) or None, and for several objectives the costs
            (S, M) of every objective; None when this recorder has no record of the batch.

        Raises
        ------
        ConfigError
            When the recorder holds a record for this batch but for other gains.
        """
        ...

    def record(
        self,
        problem: Problem,
        K: Array,
        costs: Array,
        penalised: NDArray[np.bool_],
        reasons: list[str],
    ) -> None:
        """Take note of the batch just evaluated (``problem``'s counts and history include it).

        Parameters
        ----------
        problem : Problem
        K : ndarray, shape (S, 3)
            The gains of the batch, ``[kc (N/m), ti (s), td (s)]`` per row.
        costs : ndarray, shape (S,)
            Their costs, in the objective's unit (`PENALTY` where penalised).
        penalised : ndarray of bool, shape (S,)
        reasons : list of str
            Why each candidate was penalised ("" where it was not).
        """
        ...


class Listener:
    """A `Recorder` that only listens: ``fn(problem)`` after each batch, nothing replayed.

    Parameters
    ----------
    fn : callable
        Called with the `Problem` after each batch (e.g. a `tuning.progress.ProgressBar`).
    """

    def __init__(self, fn: Callable[[Problem], None]) -> None:
        self.fn = fn

    def replayed(self, K: Array) -> None:
        """Nothing recorded: every batch is simulated."""
        return None

    def record(
        self,
        problem: Problem,
        K: Array,
        costs: Array,
        penalised: NDArray[np.bool_],
        reasons: list[str],
    ) -> None:
        """Call ``fn(problem)``."""
        self.fn(problem)


@dataclass(frozen=True)
class Bounds:
    """Search bounds of ``[kc (N/m), ti (s), td (s)]``.

    Parameters
    ----------
    kc, ti, td : (float, float)
        Lowest and highest value of each gain.
    log_kc : bool
        Search Kc on a log scale (the default: its plausible range spans decades).
    log_ti : bool
        Search τI on a log scale (the default: the default range spans four decades, and
        on a linear scale every optimum of the plant suite sat in its first 0.4 %).
    """

    kc: tuple[float, float]
    ti: tuple[float, float]
    td: tuple[float, float]
    log_kc: bool = True
    log_ti: bool = True

    def __post_init__(self) -> None:
        for key in ("kc", "ti", "td"):
            lo, hi = getattr(self, key)
            if not (np.isfinite(lo) and np.isfinite(hi)):
                raise ConfigError(f"bounds.{key} must be finite numbers (got [{lo}, {hi}])")
            if not lo < hi:
                raise ConfigError(
                    f"bounds.{key} must be [low, high] with low < high (got [{lo}, {hi}])"
                )
        if self.kc[0] <= 0 and self.log_kc:
            raise ConfigError(
                f"bounds.kc must be > 0 for a log-scale search (got low = {self.kc[0]}); "
                "give a positive low bound or set bounds.log_kc = false"
            )
        if self.ti[0] <= 0:
            raise ConfigError(f"bounds.ti must be > 0, s (got low = {self.ti[0]})")
        if self.td[0] < 0:
            raise ConfigError(f"bounds.td must be >= 0, s (got low = {self.td[0]})")

    @classmethod
    def from_ultimate(cls, ku: float, pu: float) -> Bounds:
        """Default bounds from the ultimate gain ``ku`` (units of u per y) and period ``pu`` (s).

        ``kc`` in [1e-5, 20]·Ku (log), ``ti`` in [0.02, 200]·Pu (log), ``td`` in [0, 2]·Pu.
        Measured (``benchmarks/bounds_study.py``): the IAE optima of a filtered PID on the 18
        plants of ``configs/suite`` lie at Kc/Ku in [0.42, 4.7], τI/Pu in [0.11, 0.86] and
        τD/Pu in [0.065, 0.45], and this box holds them all with a margin of 4× in Kc, 5× in
        τI and 4× in τD (DE at 2,000 evaluations reaches them in it in 36 of 36 runs,
        ``--check-default``); the box before it (Kc <= Ku, τI >= 0.5 Pu) held 3 of the 18, because
        a PID's phase lead keeps a loop stable well above Ku. τD stops at 2 Pu, not 10: a
        long derivative with a very short integral time is a deceptive local optimum (5 of the
        study's 72 wide-box runs ended in it, and 2 of 6 DE runs on the README's real loop
        with τD up to 10 Pu, none of 6 with 2 Pu). The low Kc and the high τI keep the paper's
        GA PID (Kc ≈ Ku/1000, τI ≈ 14 Pu) inside; its τD ≈ 2.6 Pu is why ``configs/paper.toml``
        keeps its own box.
        """
        return cls((1e-5 * ku, 20.0 * ku), (0.02 * pu, 200.0 * pu), (0.0, 2.0 * pu))

    @property
    def low(self) -> Array:
        """Lower corner ``[kc, ti, td]``."""
        return np.array([self.kc[0], self.ti[0], self.td[0]])

    @property
    def high(self) -> Array:
        """Upper corner ``[kc, ti, td]``."""
        return np.array([self.kc[1], self.ti[1], self.td[1]])

    def from_unit(self, U: Array) -> Array:
        """Map points of the unit cube (S, 3) to gains (S, 3)."""
        U = np.clip(np.atleast_2d(np.asarray(U, dtype=float)), 0.0, 1.0)
        K = self.low + U * (self.high - self.low)
        for i, (key, log) in enumerate((("kc", self.log_kc), ("ti", self.log_ti))):
            if log:
                lo, hi = np.log(getattr(self, key)[0]), np.log(getattr(self, key)[1])
                K[:, i] = np.exp(lo + U[:, i] * (hi - lo))
        return np.clip(K, self.low, self.high)

    def to_unit(self, K: Array) -> Array:
        """Map gains (S, 3) to the unit cube (inverse of `from_unit`)."""
        K = np.atleast_2d(np.asarray(K, dtype=float))
        U = (K - self.low) / (self.high - self.low)
        for i, (key, log) in enumerate((("kc", self.log_kc), ("ti", self.log_ti))):
            if log:
                lo, hi = np.log(getattr(self, key)[0]), np.log(getattr(self, key)[1])
                with np.errstate(divide="ignore", invalid="ignore"):
                    U[:, i] = (np.log(K[:, i]) - lo) / (hi - lo)
        return U

    def contains(self, K: Array) -> NDArray[np.bool_]:
        """Which rows of ``K`` (S, 3) lie inside the bounds (inclusive).

        ``ti = inf`` (no integral action) counts as inside.
        """
        K = np.atleast_2d(np.asarray(K, dtype=float))
        inside = (K >= self.low) & (K <= self.high)
        inside[:, 1] |= np.isposinf(K[:, 1])
        return np.all(inside, axis=1)


@dataclass
class History:
    """Every evaluated candidate: gains (S, 3), cost, batch number, and why it was penalised."""

    K: list[Array] = field(default_factory=list)
    cost: list[Array] = field(default_factory=list)
    batch: list[Array] = field(default_factory=list)
    penalised: list[Array] = field(default_factory=list)
    time: list[Array] = field(default_factory=list)
    reason: list[list[str]] = field(default_factory=list)
    violation: list[Array] = field(default_factory=list)
    #: with several objectives, every objective's costs (S, M) per batch (``cost`` holds the
    #: first column)
    costs: list[Array] = field(default_factory=list)

    def cost_matrix(self) -> Array:
        """Every objective's cost of each evaluation (N, M); (N, 1) for a single objective."""
        if self.costs:
            return np.concatenate(self.costs)
        return np.concatenate(self.cost)[:, None] if self.cost else np.zeros((0, 1))

    def arrays(self) -> tuple[Array, Array, NDArray[np.int64], NDArray[np.bool_]]:
        """``(K, cost, batch, penalised)`` as arrays over all evaluations, in order."""
        if not self.K:
            return np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=int), np.zeros(0, dtype=bool)
        return (
            np.concatenate(self.K),
            np.concatenate(self.cost),
            np.concatenate(self.batch),
            np.concatenate(self.penalised),
        )

    def reasons(self) -> list[str]:
        """Why each evaluation was penalised ("" where it was not)."""
        return [r for batch in self.reason for r in batch]

    def violations(self) -> Array:
        """The constraints' total violation of each evaluation (0: feasible, all 0 if none)."""
        return np.concatenate(self.violation) if self.violation else np.zeros(0)

    def times(self) -> Array:
        """Wall time (s since the first evaluation began) at which each evaluation's batch ended."""
        return np.concatenate(self.time) if self.time else np.zeros(0)


class Problem:
    """What a tuner sees: bounds, budget, and ``evaluate`` for a batch of gains.

    Parameters
    ----------
    loop : Loop
    scenario : Scenario
        A closed-loop scenario.
    objective : Objective or MultiObjective
        One objective, or several (`evaluate_multi` gives their costs, one column each, from
        one simulation of the batch).
    bounds : Bounds
    budget : int
        Most evaluations (candidates simulated) allowed.
    structure : PID
        Derivative options of the tuned PID (the gains vary, the structure does not).
    n_jobs : int
        Worker processes for a batch (joblib); in-process for small batches.
    min_chunk : int
        Smallest chunk worth a worker (candidates).
    constraints : sequence of Constraint, optional
        Bounds on criteria (`tuning.constraints`): every candidate's total violation is
        recorded, `evaluate_with_violation` gives it to tuners that take constraints, and
        the best candidate is the best feasible one (the least violating while none is).
    recorders : iterable of Recorder, optional
        Asked for recorded answers before each batch and told of it after (see `Recorder`);
        more can be appended to ``recorders`` before the first batch. None: every batch is
        simulated, nothing else happens.
    """

    def __init__(
        self,
        loop: Loop,
        scenario: Scenario,
        objective: Objective | MultiObjective,
        bounds: Bounds,
        budget: int,
        structure: PID | None = None,
        n_jobs: int = 1,
        min_chunk: int = 64,
        constraints: Sequence[Constraint] = (),
        recorders: Iterable[Recorder] = (),
        spread: Spread | None = None,
        integrals: str = "samples",
    ) -> None:
        if scenario.open_loop:
            raise ConfigError(
                f"scenario {scenario.name!r} is open loop (it gives a force); tune on a "
                "closed-loop scenario with a setpoint"
            )
        if isinstance(budget, bool) or not isinstance(budget, int | np.integer) or budget < 1:
            raise ConfigError(f"budget must be an integer >= 1 (got {budget!r})")
        if isinstance(n_jobs, bool) or not isinstance(n_jobs, int | np.integer) or n_jobs < 1:
            raise ConfigError(f"jobs must be an integer >= 1 (got {n_jobs!r})")
        if not np.any(scenario.exogenous()):
            raise ConfigError(
                f"scenario {scenario.name!r} has a zero set-point, no road, no load and no "
                "noise: every controller scores 0 on it; tune on a scenario with a set-point, "
                "a road, a load or noise"
            )
        self.loop = loop
        self.scenario = scenario
        self.objective = objective
        #: how many costs each candidate gets (1, or 2 to 3 for several objectives)
        self.n_objectives = n_objectives(objective)
        self.bounds = bounds
        self.budget = int(budget)
        self.structure = structure or PID()
        self.n_jobs = int(n_jobs)
        self.min_chunk = int(min_chunk)
        self.history = History()
        self.n_evals = 0
        self.n_batches = 0
        self.best_cost = np.inf
        self.best_K: Array | None = None
        self.best_violation = np.inf
        self.constraints: tuple[Constraint, ...] = tuple(constraints)
        self._robust = any(c.name in ROBUSTNESS_KEYS for c in self.constraints)
        from tuning.config import road_unfelt

        if (unfelt := road_unfelt(loop, scenario)) is not None:
            warnings.warn(unfelt, stacklevel=2)
        self._ride = objective.ride or any(c.name in RIDE for c in self.constraints)
        if self._ride:
            from tuning.ride import has_outputs

            if not has_outputs(loop.plant):
                raise ConfigError(
                    f"objective {objective.name!r} or a constraint reads ride criteria (comfort, "
                    "tyre load, travel), which need a quarter-car plant (kind = 'quarter-car')"
                )
        self._exact = self._ride and _exact_ride(self)
        self._closed_form = integrals == "exact" and _closed_form(self)
        self.n_out_of_bounds = 0
        self.info: dict[str, float] = {}
        self.t0: float | None = None
        self.recorders: list[Recorder] = list(recorders)
        self.spread = spread

    @property
    def remaining(self) -> int:
        """Evaluations left in the budget."""
        return self.budget - self.n_evals

    @property
    def exhausted(self) -> bool:
        """True when the budget is spent."""
        return self.n_evals >= self.budget

    def evaluate(self, K: Array) -> Array:
        """Costs of a batch of gains ``K`` (S, 3) = ``[kc, ti, td]`` per row.

        Rows beyond the remaining budget are not simulated and cost +inf; a tuner should
        check `remaining` and stop once `exhausted`. Unstable loops cost `PENALTY`. Rows
        outside the bounds are simulated as given and counted in ``n_out_of_bounds``.
        """
        return self.evaluate_with_violation(K)[0]

    def evaluate_with_violation(self, K: Array) -> tuple[Array, Array]:
        """``(costs, violation)`` of a batch: `evaluate`, and the constraints' total violation.

        The violation (S,) is 0 where every constraint holds (always, without constraints),
        relative to the bounds (`tuning.constraints`), `tuning.constraints.HUGE_VIOLATION` for
        an unstable loop, +inf for rows beyond the budget. One call is one batch: the
        candidates are counted once, whichever of the two a tuner reads. With several
        objectives the costs are the first objective's (`evaluate_multi` gives them all).
        """
        costs, violation = self._evaluate(K)
        return costs[:, 0], violation

    def evaluate_multi(self, K: Array) -> tuple[Array, Array]:
        """``(costs, violation)`` of a batch with every objective's cost: (S, M) and (S,).

        One simulation of the batch gives every objective (M = 1 for a single objective),
        counted in the budget once; rows beyond the budget cost +inf in every objective, as
        in `evaluate_with_violation`, and a penalised candidate costs `PENALTY` in every one.
        """
        return self._evaluate(K)

    def _evaluate(self, K: Array) -> tuple[Array, Array]:
        """Score, count and record a batch: costs (S, M) and violation (S,)."""
        K = np.atleast_2d(np.asarray(K, dtype=float))
        if K.ndim != 2 or K.shape[1] != 3:
            raise ValueError(f"evaluate takes gains of shape (S, 3); got {K.shape}")
        m = self.n_objectives
        costs = np.full((K.shape[0], m), np.inf)
        violation = np.full(K.shape[0], np.inf)
        n = min(K.shape[0], self.remaining)
        if n <= 0:
            return costs, violation
        if self.t0 is None:
            self.t0 = time.perf_counter()
        Kb = K[:n].copy()
        self.n_out_of_bounds += int(np.sum(~self.bounds.contains(Kb)))
        answer = self._replayed(Kb)
        if answer is None:
            C, why, v = self._score(Kb)
            C = np.asarray(C, dtype=float).reshape(n, m)
            bad = np.array([bool(w) for w in why], dtype=bool)
            C = np.where(bad[:, None], PENALTY, np.minimum(C, PENALTY))
            v = np.where(bad & (v == 0), HUGE_VIOLATION, v) if self.constraints else v
        else:
            c, bad, why = answer[:3]
            v = answer[3] if len(answer) > 3 and answer[3] is not None else np.zeros(n)
            recorded = answer[4] if len(answer) > 4 else None
            if m > 1 and recorded is None:
                raise ConfigError(
                    f"--resume: batch {self.n_batches} of the checkpoint has one cost per "
                    f"candidate, but the run has {m} objectives; start a new run"
                )
            C = np.asarray(c, dtype=float)[:, None] if m == 1 else np.asarray(recorded, float)
        c = C[:, 0].copy()
        costs[:n] = C
        violation[:n] = v
        with _signals_held():  # the history, the counts and the best so far agree
            self.history.K.append(Kb)
            self.history.cost.append(c)
            if m > 1:
                self.history.costs.append(C)
            self.history.batch.append(np.full(n, self.n_batches))
            self.history.penalised.append(bad)
            self.history.reason.append(why)
            self.history.violation.append(np.asarray(v, dtype=float))
            self.history.time.append(np.full(n, time.perf_counter() - self.t0))
            self.n_evals += n
            self.n_batches += 1
            self._update_best(Kb, c, np.asarray(v, dtype=float))
        for recorder in self.recorders:
            recorder.record(self, Kb, c, bad, why)
        return costs, violation

    def front(self) -> NDArray[np.intp]:
        """Indices into the history of the Pareto front of everything evaluated so far.

        The non-dominated candidates (`tuning.pareto.front`, sorted by the first objective)
        among the feasible ones that were not penalised; when no candidate is both, the least
        violating one that was not penalised alone (the run's result is then infeasible, as
        for one objective). Empty before the first batch, and when every candidate was
        penalised (an unstable loop, say): there is no front then.
        """
        from tuning import pareto

        C = self.history.cost_matrix()
        if C.shape[0] == 0:
            return np.zeros(0, dtype=np.intp)
        pen = np.concatenate(self.history.penalised)
        v = self.history.violations()
        ok = ~pen & (v <= 0) & np.all(np.isfinite(C), axis=1)
        if not np.any(ok):
            if np.all(pen):
                return np.zeros(0, dtype=np.intp)
            viol = np.where(np.isnan(v) | pen, np.inf, v)
            return np.array([int(np.argmin(viol))], dtype=np.intp)
        rows = np.flatnonzero(ok)
        if C.shape[1] == 1:
            return rows[[int(np.argmin(C[rows, 0]))]]
        return rows[pareto.front(C[rows])]

    def knee(self) -> Gains:
        """The gains of the front's knee so far (`tuning.pareto.knee`); one objective: the best."""
        from tuning import pareto

        idx = self.front()
        if idx.size == 0:  # nothing evaluated (an error), or every candidate penalised
            return self.best()[0]
        C = self.history.cost_matrix()[idx]
        i = idx[pareto.knee(C)] if C.shape[1] > 1 and idx.size > 1 else idx[0]
        K = np.concatenate(self.history.K)
        kc, ti, td = K[i]
        return Gains(float(kc), None if np.isinf(ti) else float(ti), float(td))

    def _update_best(self, K: Array, c: Array, v: Array) -> None:
        """Keep the best candidate: the cheapest feasible one, else the least violating.

        Deb's first rule; without constraints simply the lowest cost.
        """
        if not self.constraints:
            i = int(np.argmin(c))
            if c[i] < self.best_cost:
                self.best_cost, self.best_K, self.best_violation = float(c[i]), K[i].copy(), 0.0
            return
        feasible = v <= 0
        if np.any(feasible):
            i = int(np.flatnonzero(feasible)[np.argmin(c[feasible])])
            if self.best_violation > 0 or c[i] < self.best_cost:
                self.best_cost, self.best_K, self.best_violation = float(c[i]), K[i].copy(), 0.0
        elif self.best_violation > 0:
            i = int(np.argmin(v))
            if v[i] < self.best_violation:
                self.best_cost, self.best_K = float(c[i]), K[i].copy()
                self.best_violation = float(v[i])

    def _replayed(self, K: Array) -> tuple[Array, NDArray[np.bool_], list[str]] | None:
        """The first recorder's answer for the batch ``K``, or None if none has one."""
        for recorder in self.recorders:
            answer = recorder.replayed(K)
            if answer is not None:
                return answer
        return None

    def _score(self, K: Array) -> tuple[Array, list[str], Array]:
        """Score a batch: on the loop, or on every variant of a spread of plants, aggregated.

        Over a spread (`Spread`) the batch is scored on each variant's loop (the nominal is
        variant 0); the costs (V, S) are aggregated (worst case, mean or a quantile) and the
        violations by the worst variant's (`tuning.uncertainty`); a candidate penalised on
        one variant is penalised, with that variant named.
        """
        if self.spread is None:
            return self.score_on(K, self.loop)
        costs, viols, whys = [], [], []
        for i, loop in enumerate(self.spread.loops):
            c, why, v = self.score_on(K, loop)
            bad = np.array([bool(w) for w in why], dtype=bool)
            costs.append(np.where(bad if np.ndim(c) == 1 else bad[:, None], np.inf, c))
            viols.append(v)
            whys.append([f"variant {i}: {w}" if w else "" for w in why])
        why = [next((w[j] for w in whys if w[j]), "") for j in range(K.shape[0])]
        u = self.spread.uncertainty
        stacked = np.stack(costs)
        if stacked.ndim == 3:  # several objectives: each aggregated over the variants
            agg = np.stack([u.aggregate(stacked[:, :, k]) for k in range(stacked.shape[2])], 1)
            return agg, why, u.violation(np.stack(viols))
        return u.aggregate(stacked), why, u.violation(np.stack(viols))

    def score_on(self, K: Array, loop: Loop) -> tuple[Array, list[str], Array]:
        """Simulate and score a batch on ``loop``, in chunks when its trajectories would not fit.

        Not counted in the budget or the history: `evaluate` does that; this is also how a
        report scores gains on each variant of a spread.

        An objective that reads trajectories makes the simulator keep ``y`` and ``u`` for
        every candidate (16 bytes a sample each): a batch is then scored in chunks of at most
        `TRAJECTORY_BYTES`, so that memory stays bounded whatever the batch size. Costs are
        per candidate, so chunks change nothing else. Returns the costs, why each candidate
        is penalised, and the constraints' violations.
        """
        if self._closed_form:  # exact ISE and ITSE: no simulation (`tuning.covariance`)
            resp = self._with_robustness(_closed_form_response(loop, self, K), K, loop)
            return *self._costs(resp, K), self._violation(resp, K)
        if self._exact:  # exact RMS on an ISO 8608 road: no simulation (`tuning.ride`)
            from tuning.ride import stationary_response

            resp = self._with_robustness(
                stationary_response(loop, self.scenario, self.structure, K), K
            )
            return *self._costs(resp, K), self._violation(resp, K)
        if not self.objective.trajectories:
            resp = self._with_robustness(self._simulate(K, loop), K, loop)
            return *self._costs(resp, K), self._violation(resp, K)
        per_candidate = 16 * (self.scenario.n_steps + 1)
        size = max(1, TRAJECTORY_BYTES // per_candidate)
        costs, why, viol = [], [], []
        for i in range(0, K.shape[0], size):
            resp = self._with_robustness(
                self._simulate(K[i : i + size], loop), K[i : i + size], loop
            )
            c, w = self._costs(resp, K[i : i + size])
            costs.append(c)
            why += w
            viol.append(self._violation(resp, K[i : i + size]))
        return np.concatenate(costs), why, np.concatenate(viol)

    def _with_robustness(self, resp, K: Array, loop: Loop | None = None):
        """The response, with the robustness criteria if the objective or a constraint reads them.

        One batched computation of `tuning.robustness` for the batch.
        """
        if self._robust or self.objective.robustness:
            from tuning.robustness import robustness

            loop = loop or self.loop
            extra = robustness(loop, self.structure, K)
            resp.criteria.update({k: v for k, v in extra.items() if k in ROBUSTNESS_KEYS})
        if self._ride and not self._exact:
            from tuning import ride

            loop = loop or self.loop
            if ride.applies(loop, self.scenario):
                resp.criteria.update(
                    ride.criteria(loop, self.scenario, self.structure, K, resp.stable)
                )
        return resp

    def _violation(self, resp, K: Array) -> Array:
        """The constraints' total violation of a simulated batch (zeros without constraints).

        Robustness criteria (`tuning.robustness`) are in the response when a constraint needs
        them (`_with_robustness`). A constraint on a criterion the scenario leaves undefined
        for every stable candidate (an overshoot without a set-point step) is a ConfigError at
        the first batch.
        """
        if not self.constraints:
            return np.zeros(K.shape[0])
        criteria = resp.criteria
        for c in self.constraints:
            if c.name not in criteria:  # a ride criterion, without a quarter car on a road
                raise ConfigError(
                    f"constraint {c} needs a quarter-car plant on a scenario with a road "
                    f"({c.name} is a ride criterion); scenario {self.scenario.name!r} has none"
                )
        if self.n_batches == 0 and np.any(resp.stable):
            for c in self.constraints:
                if np.all(np.isnan(np.asarray(criteria[c.name], float)[resp.stable])):
                    raise ConfigError(
                        f"constraint {c} cannot be met or missed: {c.name} is undefined on "
                        f"scenario {self.scenario.name!r} (e.g. an overshoot without a "
                        "set-point step, a load IAE without a load)"
                    )
        return total_violation(self.constraints, criteria)

    def _simulate(self, K: Array, loop: Loop | None = None):
        """Simulate a batch on ``loop`` (the problem's); a dead worker's batch is retried once."""
        for attempt in (1, 2):
            try:
                return simulate(
                    loop or self.loop,
                    self.scenario,
                    self.structure,
                    K,
                    trajectories=self.objective.trajectories,
                    n_jobs=self.n_jobs,
                    min_chunk=self.min_chunk,
                )
            except Exception as exc:
                if not _is_worker_death(exc):
                    raise
                if attempt == 2:
                    raise WorkerError(
                        f"a worker process died twice while scoring batch {self.n_batches} "
                        f"({K.shape[0]} candidates): {str(exc).splitlines()[0]}"
                    ) from exc
                warnings.warn(
                    f"a worker process died while scoring batch {self.n_batches}; retrying it",
                    stacklevel=2,
                )
        raise AssertionError("unreachable")

    def _costs(self, resp, K: Array) -> tuple[Array, list[str]]:
        """The objective's costs for a simulated batch, and why a candidate is penalised.

        An unstable loop, a non-finite cost, or an objective that raises for a candidate
        (found by scoring the batch's candidates one by one) is penalised with its reason;
        an objective that returns the wrong shape, or fails on every candidate of the first
        batch, is a ConfigError (a bug in the objective, not in the candidates).
        """
        n = resp.size
        name = self.objective.name
        shape = (n,) if self.n_objectives == 1 else (n, self.n_objectives)
        why = ["" if s else "unstable loop" for s in resp.stable]
        try:
            c = np.asarray(self._call_objective(resp), dtype=float)
        except ConfigError:
            raise
        except Exception:
            c = np.full(shape, np.nan)
            for i in range(n):
                try:
                    c[i] = np.asarray(
                        self._call_objective(resp.subset(np.array([i]))), dtype=float
                    )[0]
                except ConfigError:
                    raise
                except Exception as exc:
                    why[i] = why[i] or f"objective raised {type(exc).__name__}: {exc}"
        if c.shape != shape:
            raise ConfigError(
                f"objective {name!r} returned shape {c.shape} for a batch of {n}; "
                f"it must return one cost per candidate, shape ({n},)"
            )
        rows = c if c.ndim == 2 else c[:, None]
        for i in np.flatnonzero(~np.all(np.isfinite(rows), axis=1)):
            if not why[i]:
                nan = np.any(np.isnan(rows[i]))
                why[i] = "objective returned NaN" if nan else "objective returned inf"
        failed = [w for w, s in zip(why, resp.stable, strict=True) if w and s]
        if self.n_batches == 0 and failed and len(failed) == int(resp.stable.sum()):
            raise ConfigError(
                f"objective {name!r} failed on every stable candidate of the first batch "
                f"({failed[0]}, e.g. for gains {K[int(np.flatnonzero(resp.stable)[0])].tolist()}); "
                "it must return a finite cost per candidate"
            )
        return c, why

    def _call_objective(self, resp):
        """The objective's costs; an objective that exits the interpreter is a ConfigError.

        Signals (KeyboardInterrupt, `tuning.session.SignalError`) pass through untouched.
        """
        try:
            return self.objective(resp)
        except SystemExit as exc:
            raise ConfigError(
                f"objective {self.objective.name!r} raised SystemExit({exc.code!r}); an "
                "objective must return one cost per candidate, not exit"
            ) from None

    def penalties(self) -> dict[str, int]:
        """How many candidates were penalised, by reason."""
        out: dict[str, int] = {}
        for r in self.history.reasons():
            if r:
                key = r if not r.startswith("objective raised") else r.split(":")[0]
                out[key] = out.get(key, 0) + 1
        return out

    @property
    def feasible(self) -> bool:
        """Whether the best candidate meets every constraint (True without constraints)."""
        return self.best_violation <= 0

    def best(self) -> tuple[Gains, float]:
        """The best gains evaluated so far and their cost."""
        if self.best_K is None:
            raise RuntimeError("no candidate has been evaluated")
        kc, ti, td = self.best_K
        return Gains(float(kc), None if np.isinf(ti) else float(ti), float(td)), self.best_cost
