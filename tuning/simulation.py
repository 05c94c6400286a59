"""Batched closed-loop simulation: S candidate controllers scored at once.

The loop of each candidate is linear; with piecewise-constant inputs its zero-order-hold
discretisation is exact at the samples. All S transition matrices come from one batched
matrix exponential; the compiled kernel (`tuning._kernel`) steps them and accumulates the
criteria without storing trajectories unless asked. Unstable candidates are found from the
eigenvalues before stepping: they are not stepped, and their criteria are +inf.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

import numpy as np
from joblib import Parallel, delayed
from numpy.typing import NDArray
from scipy.linalg import expm
from threadpoolctl import ThreadpoolController

from tuning import _kernel as kern
from tuning.controllers import IMC, PID, Block, structure_groups
from tuning.criteria import NAMES
from tuning.loop import Batch, Loop
from tuning.scenario import Scenario

Array = NDArray[np.float64]

Controller = PID | IMC

#: criteria of a `Response`, in the order of the paper's Tables 4–5 (see `tuning.criteria`)
CRITERIA = NAMES


@dataclass(frozen=True)
class Response:
    """The simulated response of S candidates to one scenario.

    Attributes
    ----------
    t : (K+1,) ndarray
        Sample instants, s.
    r, road : (K+1,) ndarray
        Set-point and road height, m (in open loop ``r`` is 0 and ``force`` holds the input).
    y, u : (S, K+1) ndarray or None
        Displacement ``Zs − Zus`` (m) and actuator force (N); None on the fast path; NaN rows
        for unstable candidates, which are never stepped.
    stable : (S,) bool ndarray
        False where the loop has an eigenvalue with positive real part.
    criteria : dict of str to (S,) ndarray
        See `CRITERIA`. Integrals in m²·s, m·s, m²·s², m·s²; times in s (inf: never, e.g.
        never settles); overshoot in % of the set-point; steady-state error in m (the limit
        ``t → ∞`` with the final inputs held); max_force in N. All +inf for unstable loops.
    """

    t: Array
    r: Array
    road: Array
    stable: NDArray[np.bool_]
    criteria: dict[str, Array]
    y: Array | None = None
    u: Array | None = None
    force: Array | None = None

    @property
    def size(self) -> int:
        """Number of candidates S."""
        return self.stable.shape[0]

    def __getitem__(self, name: str) -> Array:
        """The criterion ``name`` for all candidates."""
        return self.criteria[name]

    def subset(self, idx: Array) -> Response:
        """The response of the candidates ``idx`` only."""
        return Response(
            t=self.t,
            r=self.r,
            road=self.road,
            stable=self.stable[idx],
            criteria={k: v[idx] for k, v in self.criteria.items()},
            y=None if self.y is None else self.y[idx],
            u=None if self.u is None else self.u[idx],
            force=self.force,
        )


def discretise(batch: Batch, dt: float) -> tuple[Array, Array]:
    """Exact zero-order-hold discretisation of a batch: ``Φ = e^{A dt}``, ``Γ = ∫ e^{Aτ} dτ B``.

    Parameters
    ----------
    batch : Batch
    dt : float
        Step, s.

    Returns
    -------
    phi : (S, n, n) ndarray
    gam : (S, n, 2) ndarray
    """
    S, n, _ = batch.A.shape
    m = batch.B.shape[2]
    M = np.zeros((S, n + m, n + m))
    M[:, :n, :n] = batch.A * dt
    M[:, :n, n:] = batch.B * dt
    E = expm(M)
    return E[:, :n, :n], E[:, :n, n:]


def unstable(A: Array) -> NDArray[np.bool_]:
    """Which systems of a batch ``A`` (S, n, n) have an eigenvalue with real part > 0.

    The threshold is relative, ``1e-9 · max(1, max|λ|)``, so that modes on the imaginary axis
    (the IMC's exact pole–zero cancellations) count as not unstable.
    """
    out = ~np.all(np.isfinite(A), axis=(1, 2))  # gains that overflowed the matrices
    ok = np.flatnonzero(~out)
    if ok.size:
        lam = np.linalg.eigvals(A[ok])
        finite = np.all(np.isfinite(lam), axis=1)
        scale = np.maximum(1.0, np.max(np.abs(np.where(np.isfinite(lam), lam, 0)), axis=1))
        out[ok] = ~finite | (np.max(lam.real, axis=1) > 1e-9 * scale)
    return out


def _steady_state(batch: Batch, w_final: Array) -> Array:
    """``y(∞)`` with the inputs held at ``w_final``, m; inf where A is singular."""
    S = batch.size
    out = np.full(S, np.inf)
    rhs = -(batch.B @ w_final)  # (S, n)
    try:
        x = np.linalg.solve(batch.A, rhs[..., None])[..., 0]
        out = np.einsum("sn,sn->s", batch.Cy, x) + batch.Dy @ w_final
    except np.linalg.LinAlgError:
        for s in range(S):
            try:
                x = np.linalg.solve(batch.A[s], rhs[s])
                out[s] = batch.Cy[s] @ x + batch.Dy[s] @ w_final
            except np.linalg.LinAlgError:
                pass
    return out


def _interruptible(fn: Any, *args: Any) -> None:
    """``fn(*args)`` for a compiled kernel that releases the GIL, run so that signals get through.

    The kernel runs in a daemon thread while this thread waits in short slices: Ctrl-C or
    SIGTERM raise here within ~0.1 s instead of after the whole batch (a 2e7-step batch takes
    seconds). An interrupted kernel finishes in the background into arrays nobody reads.
    """
    error: list[BaseException] = []

    def run() -> None:
        try:
            fn(*args)
        except BaseException as exc:  # noqa: BLE001  (re-raised in the caller's thread)
            error.append(exc)

    thread = threading.Thread(target=run, name="tuning-kernel", daemon=True)
    thread.start()
    while thread.is_alive():
        thread.join(0.1)
    if error:
        raise error[0]


def _run_batch(batch: Batch, scenario: Scenario, trajectories: bool) -> tuple[Array, ...]:
    """Step one batch through the scenario; returns (criteria array, stable, y, u)."""
    S = batch.size
    w = scenario.inputs()
    r = scenario.reference()
    r_final = 0.0 if scenario.open_loop else float(r[-1])
    norm = r_final if r_final != 0.0 else 1.0
    bad = unstable(batch.A)
    good = np.flatnonzero(~bad)
    raw = np.full((kern.N_OUT + 1, S), np.inf)  # the kernel's rows, then y(inf)
    K1 = w.shape[0]
    y = np.full((S, K1), np.nan) if trajectories else None
    u = np.full((S, K1), np.nan) if trajectories else None
    if good.size:
        sub = Batch(*(getattr(batch, f)[good] for f in ("A", "B", "Cy", "Dy", "Cu", "Du")))
        phi, gam = discretise(sub, scenario.dt)
        out = np.empty((kern.N_OUT, good.size))
        ys = np.empty((good.size, K1)) if trajectories else np.empty((0, 0))
        us = np.empty((good.size, K1)) if trajectories else np.empty((0, 0))
        _interruptible(
            kern.kernel(phi.shape[1], kern.block_size(good.size)),
            np.ascontiguousarray(phi.transpose(1, 2, 0)),
            np.ascontiguousarray(gam.transpose(1, 2, 0)),
            np.ascontiguousarray(sub.Cy.T),
            np.ascontiguousarray(sub.Dy.T),
            np.ascontiguousarray(sub.Cu.T),
            np.ascontiguousarray(sub.Du.T),
            np.ascontiguousarray(w),
            np.ascontiguousarray(r),
            float(scenario.dt),
            norm,
            0.05,
            out,
            ys,
            us,
        )
        raw[: kern.N_OUT, good] = out
        raw[-1, good] = _steady_state(sub, w[-1])
        if trajectories:
            y[good] = ys
            u[good] = us
    # a loop that passed the eigenvalue test but overflowed is unstable too
    overflow = ~np.all(np.isfinite(raw[[kern.ISE, kern.ZMAX, kern.UMAX]]), axis=0)
    bad = bad | overflow
    raw[:, bad] = np.inf
    return raw, ~bad, y, u


def _criteria(raw: Array, stable: NDArray[np.bool_], scenario: Scenario) -> dict[str, Array]:
    """Turn the kernel's raw columns into named criteria in the units of `Response`."""
    r_final = 0.0 if scenario.open_loop else float(scenario.reference()[-1])
    norm = r_final if r_final != 0.0 else 1.0
    zmax = raw[kern.ZMAX]
    step = r_final != 0.0
    nan = np.full(raw.shape[1], np.nan)
    with np.errstate(invalid="ignore"):
        c = {
            "overshoot": np.maximum(zmax - 1.0, 0.0) * 100.0 if step else nan,
            "peak": zmax * norm,
            "peak_time": raw[kern.TPEAK],
            "rise_time": raw[kern.T90] - raw[kern.T10] if step else nan,
            "rise_time_first": raw[kern.T100] if step else nan,
            "settling_time": raw[kern.TSETTLE] if step else nan,
            "steady_state_error": r_final - raw[-1],
            "final_value": raw[kern.YFINAL],
            "steady_state": raw[-1],
            "ise": raw[kern.ISE],
            "iae": raw[kern.IAE],
            "itse": raw[kern.ITSE],
            "itae": raw[kern.ITAE],
            "max_force": raw[kern.UMAX],
        }
    for v in c.values():
        v[~stable] = np.inf
    return c


def batches(loop: Loop, controller: Controller, K: Array | None) -> list[tuple[Array, Batch]]:
    """The closed-loop batches of a set of candidates, one per controller structure.

    Returns
    -------
    list of (indices, Batch)
        ``indices`` into the rows of ``K`` (all of ``[0]`` for an IMC).
    """
    if isinstance(controller, IMC):
        block = controller.block(loop.plant, loop.tau_v, loop.tau_m)
        return [(np.array([0]), loop.closed(block))]
    K = np.atleast_2d(np.asarray(K, dtype=float))
    out = []
    for idx in structure_groups(K):
        block: Block = controller.block(K[idx], loop.tau_v)
        out.append((idx, loop.closed(block)))
    return out


_THREADPOOLS: ThreadpoolController | None = None


def _simulate_serial(
    loop: Loop, scenario: Scenario, controller: Controller | None, K: Array | None, traj: bool
) -> tuple[Array, NDArray[np.bool_], Array | None, Array | None]:
    """Simulate in this process, with one BLAS thread.

    A candidate's numbers must not depend on where it is scored: some BLAS builds round the
    small matrix products of `expm` differently with another thread count (OpenBLAS's
    Prescott and Nehalem kernels: 3.5e-7 relative in small entries of Φ, 2e-15 in a cost, a
    GA then takes another path), and a joblib worker runs with fewer threads than the main
    process. One thread everywhere makes ``--jobs`` change nothing but the speed.
    """
    global _THREADPOOLS
    if _THREADPOOLS is None:  # found once per process (a scan of the loaded libraries)
        _THREADPOOLS = ThreadpoolController()
    with _THREADPOOLS.limit(limits=1, user_api="blas"):
        return _simulate_here(loop, scenario, controller, K, traj)


def _simulate_here(
    loop: Loop, scenario: Scenario, controller: Controller | None, K: Array | None, traj: bool
) -> tuple[Array, NDArray[np.bool_], Array | None, Array | None]:
    if scenario.open_loop or controller is None:
        return _run_batch(loop.open(), scenario, traj)
    with np.errstate(over="ignore", invalid="ignore"):  # overflowing gains: flagged unstable
        groups = batches(loop, controller, K)
    S = sum(idx.size for idx, _ in groups)
    raw = np.empty((kern.N_OUT + 1, S))
    stable = np.empty(S, dtype=bool)
    K1 = scenario.n_steps + 1
    y = np.empty((S, K1)) if traj else None
    u = np.empty((S, K1)) if traj else None
    for idx, batch in groups:
        r_, s_, y_, u_ = _run_batch(batch, scenario, traj)
        raw[:, idx] = r_
        stable[idx] = s_
        if traj:
            y[idx] = y_
            u[idx] = u_
    return raw, stable, y, u


def simulate(
    loop: Loop,
    scenario: Scenario,
    controller: Controller | None = None,
    K: Array | None = None,
    *,
    trajectories: bool = False,
    n_jobs: int = 1,
    min_chunk: int = 64,
) -> Response:
    """Simulate S candidates through a scenario and compute their criteria.

    Parameters
    ----------
    loop : Loop
    scenario : Scenario
    controller : PID or IMC, optional
        Ignored (and may be None) for an open-loop scenario.
    K : (S, 3) array_like, optional
        PID gains ``[kc (N/m), ti (s), td (s)]`` per row; ti = inf for no integral action,
        td = 0 for no derivative. Not used by an IMC.
    trajectories : bool
        Also return ``y`` and ``u`` for every candidate (S × (K+1) floats each).
    n_jobs : int
        Worker processes (joblib); the batch is split in chunks of at least ``min_chunk``
        candidates, and scored in-process when it is smaller than that.
    min_chunk : int
        Smallest chunk worth sending to a worker.

    Returns
    -------
    Response
    """
    S = 1 if (K is None or isinstance(controller, IMC)) else np.atleast_2d(K).shape[0]
    n_chunks = max(1, min(n_jobs, S // max(min_chunk, 1)))
    if n_chunks == 1 or scenario.open_loop or isinstance(controller, IMC):
        raw, stable, y, u = _simulate_serial(loop, scenario, controller, K, trajectories)
    else:
        K = np.atleast_2d(np.asarray(K, dtype=float))
        parts = np.array_split(np.arange(S), n_chunks)
        res = Parallel(n_jobs=n_chunks)(
            delayed(_simulate_serial)(loop, scenario, controller, K[p], trajectories) for p in parts
        )
        raw = np.concatenate([r_[0] for r_ in res], axis=1)
        stable = np.concatenate([r_[1] for r_ in res])
        y = np.concatenate([r_[2] for r_ in res]) if trajectories else None
        u = np.concatenate([r_[3] for r_ in res]) if trajectories else None
    w = scenario.inputs()
    return Response(
        t=scenario.time(),
        r=scenario.reference(),
        road=w[:, 1],
        stable=stable,
        criteria=_criteria(raw, stable, scenario),
        y=y,
        u=u,
        force=w[:, 0] if scenario.open_loop else None,
    )
