"""Batched closed-loop simulation: S candidate controllers scored at once, on one of two paths.

- The exact linear path, for a loop without limits or dead time and a continuous controller:
  with piecewise-constant inputs the zero-order-hold discretisation of each candidate's closed
  loop is exact at the samples. All S transition matrices come from one batched matrix
  exponential; the compiled kernel steps them.
- The sampled-data path, for a loop with limits or dead time, or a controller given a sample
  time: a digital PID (`tuning.controllers.PID.digital`) with limits, rate limit and
  anti-windup, a delay line, and the continuous actuator–plant–sensor discretised exactly by
  zero-order hold (one matrix exponential for all candidates); a second compiled kernel.

Both kernels accumulate the same criteria (`tuning.criteria`) without storing trajectories
unless asked. Unstable candidates are found from the eigenvalues before stepping (of the
linearised digital loop on the sampled-data path): they are not stepped, and their criteria
are +inf.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from joblib import Parallel, delayed
from numpy.typing import NDArray
from scipy.linalg import expm
from threadpoolctl import ThreadpoolController

from tuning import _kernel as kern
from tuning import backend
from tuning.controllers import IMC, PID, Block, structure_groups
from tuning.criteria import NAMES
from tuning.errors import ConfigError
from tuning.loop import Batch, Loop
from tuning.modal import modal_form
from tuning.scenario import Scenario
from tuning.signals import constant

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


def _at_rest(w_final: Array, scenario: Scenario) -> Array:
    """The final inputs without the measurement noise (the last column when there is noise).

    The steady state is the limit with the inputs held; noise of zero mean has none.
    """
    if scenario.open_loop or not scenario.has_noise:
        return w_final
    w = np.array(w_final, dtype=float)
    w[-1] = 0.0
    return w


def _steady_state(batch: Batch, w_final: Array, with_u: bool = False) -> Array:
    """``y(∞)`` with the inputs held at ``w_final``, units of y; inf where A is singular.

    With ``with_u``: ``(y(∞), u(∞))``.
    """
    S = batch.size
    out = np.full(S, np.inf)
    uout = np.full(S, np.inf)
    rhs = -(batch.B @ w_final)  # (S, n)
    try:
        x = np.linalg.solve(batch.A, rhs[..., None])[..., 0]
        out = np.einsum("sn,sn->s", batch.Cy, x) + batch.Dy @ w_final
        uout = np.einsum("sn,sn->s", batch.Cu, x) + batch.Du @ w_final
    except np.linalg.LinAlgError:
        for s in range(S):
            try:
                x = np.linalg.solve(batch.A[s], rhs[s])
                out[s] = batch.Cy[s] @ x + batch.Dy[s] @ w_final
                uout[s] = batch.Cu[s] @ x + batch.Du[s] @ w_final
            except np.linalg.LinAlgError:
                pass
    return (out, uout) if with_u else out


def _sampled_steady_state(loop: Loop, pid: PID, K: Array, w_final: Array) -> Array:
    """``y(∞)`` of a sampled-data loop with the inputs held at ``w_final`` [r, road, load, noise].

    At rest a digital PID has the static behaviour of the continuous one (the integral makes
    the error zero; the derivative is zero), and the dead time changes nothing: so the
    linear loop without limits gives ``y(∞)`` and the command ``u(∞)`` it needs. Where that
    command lies outside the limits, the actuator rests at the nearest limit instead and
    ``y(∞)`` is the process's static response to it (a loop with an integral then keeps an
    error the limits cannot remove).
    """
    from dataclasses import replace

    lin = replace(loop, tau_v=None, tau_m=None, delay=0.0, limits=None, rate_limit=None)
    y = np.empty(K.shape[0])
    u = np.empty(K.shape[0])
    cont = PID(pid.derivative, pid.filter_n if pid.filter_n is not None else 10.0)
    for idx, batch in batches(lin, cont, K):
        y[idx], u[idx] = _steady_state(batch, w_final, with_u=True)
    if loop.limits is None:
        return y
    low, high = loop.limits
    clipped = np.clip(u, low, high)
    proc = loop.process()
    sat = clipped != u
    if np.any(sat & np.isfinite(u)):
        try:
            gain = proc.C[0] @ np.linalg.solve(proc.A, proc.B) if proc.A.size else np.zeros(3)
            static = proc.D[0] - gain  # y per unit of [a, road, load] at rest
        except np.linalg.LinAlgError:
            static = np.full(3, np.inf)
        y = np.where(sat, static[0] * clipped + static[1] * w_final[1] + static[2] * w_final[2], y)
    return y


def _interruptible(fn: Any, *args: Any) -> None:
    """``fn(*args)`` for a compiled kernel that releases the GIL, run so that signals get through.

    The kernel runs in a daemon thread while this thread waits in short slices: Ctrl-C or
    SIGTERM raise here within ~0.1 s instead of after the whole batch (a 2e7-step batch takes
    seconds). An interrupted kernel finishes in the background into arrays nobody reads. A
    forked worker (`tuning.backend.local_pool`), which takes no signal its parent does not end
    it with, calls the kernel directly (a thread start less per call, ~0.4 ms).
    """
    if backend.IN_FORKED_WORKER:
        fn(*args)
        return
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


def _readonly(a: Array) -> Array:
    """``a`` as a C-contiguous read-only array (a view when it is one already).

    The kernels are compiled for read-only signal arrays (`tuning._kernel.SIGNATURE`): a
    writable one would make numba compile a second specialisation of every variant.
    """
    out = np.ascontiguousarray(a, dtype=float)
    if out.flags.writeable:
        out = out.view()
        out.flags.writeable = False
    return out


def _columns(scenario: Scenario) -> list[int]:
    """The columns of `tuning.loop.INPUTS` a closed-loop scenario drives: r, road, [load, noise]."""
    return [0, 1] + ([2] if scenario.has_load else []) + ([3] if scenario.has_noise else [])


#: half-width of the settling band, relative (±5 %)
BAND = 0.05


class _Outputs:
    """What both paths fill for S candidates, of which ``good`` are stepped.

    The kernel's rows and ``y(∞)`` (inf for the others), and the trajectories when asked (NaN
    for the others).
    """

    def __init__(self, S: int, good: NDArray[np.intp], K1: int, trajectories: bool) -> None:
        self.good = good
        self.raw = np.full((kern.N_OUT + 1, S), np.inf)  # the kernel's rows, then y(inf)
        self.y = np.full((S, K1), np.nan) if trajectories else None
        self.u = np.full((S, K1), np.nan) if trajectories else None
        G = good.size
        self.out = np.empty((kern.N_OUT, G))
        self.ys = np.empty((G, K1)) if trajectories else np.empty((0, 0))
        self.us = np.empty((G, K1)) if trajectories else np.empty((0, 0))

    def tail(self, scenario: Scenario, norm: float) -> tuple[Any, ...]:
        """The kernels' last arguments: ``dt, norm, band, k_load, out, y_traj, u_traj``."""
        return (float(scenario.dt), norm, BAND, scenario.load_start, self.out, self.ys, self.us)

    def done(self, steady: Array, bad: NDArray[np.bool_]) -> tuple[Array, ...]:
        """Store the kernel's results and ``y(∞)``; ``(raw, stable, y, u)``.

        A loop that passed the stability test but overflowed is unstable too.
        """
        g = self.good
        self.raw[: kern.N_OUT, g] = self.out
        self.raw[-1, g] = steady
        if self.y is not None:
            self.y[g] = self.ys
            self.u[g] = self.us
        overflow = ~np.all(np.isfinite(self.raw[[kern.ISE, kern.ZMAX, kern.UMAX]]), axis=0)
        bad = bad | overflow
        self.raw[:, bad] = np.inf
        return self.raw, ~bad, self.y, self.u


def _run_batch(
    batch: Batch, scenario: Scenario, trajectories: bool, w: Array | None = None
) -> tuple[Array, ...]:
    """Step one batch through the scenario; returns (criteria array, stable, y, u).

    ``w`` are the sampled inputs matching the batch's columns (default: the scenario's
    ``inputs()``, set-point or force and road).
    """
    S = batch.size
    w = scenario.inputs() if w is None else w
    r = scenario.reference()
    r_final = 0.0 if scenario.open_loop else float(r[-1])
    norm = r_final if r_final != 0.0 else 1.0
    bad = unstable(batch.A)
    good = np.flatnonzero(~bad)
    res = _Outputs(S, good, w.shape[0], trajectories)
    steady = np.zeros(0)
    if good.size:
        sub = Batch(*(getattr(batch, f)[good] for f in ("A", "B", "Cy", "Dy", "Cu", "Du")))
        w_, r_ = _readonly(w), _readonly(r)
        tail = res.tail(scenario, norm)
        out, ys, us = tail[4:]
        form = modal_form(sub, scenario.dt)
        for in_modal, sel in ((True, np.flatnonzero(form.ok)), (False, np.flatnonzero(~form.ok))):
            if not sel.size:
                continue
            if in_modal:
                phi, gam, cy, cu = form.phi, form.gam, form.cy, form.cu
            else:  # the dense form: the loops without a well-conditioned modal one
                part = sub.select_rows(sel)
                phi, gam = (a.transpose(1, 2, 0) for a in discretise(part, scenario.dt))
                cy, cu = part.Cy.T, part.Cu.T
            whole = sel.size == good.size
            o = out if whole else np.empty((kern.N_OUT, sel.size))
            y_ = ys if whole or not ys.size else np.empty((sel.size, ys.shape[1]))
            u_ = us if whole or not us.size else np.empty((sel.size, us.shape[1]))
            mats = (phi, gam, cy, sub.Dy[sel].T, cu, sub.Du[sel].T)
            _step_linear(mats, in_modal, w_, r_, tail[:4], o, y_, u_)
            if not whole:
                out[:, sel] = o
                if ys.size:
                    ys[sel] = y_
                    us[sel] = u_
        steady = _steady_state(sub, _at_rest(w[-1], scenario))
    return res.done(steady, bad)


def _step_linear(
    mats: tuple[Array, ...],
    in_modal: bool,
    w: Array,
    r: Array,
    scalars: tuple[Any, ...],
    out: Array,
    ys: Array,
    us: Array,
) -> None:
    """Step G discretised loops with the linear kernel, in the calls of `tuning._kernel.spans`.

    ``mats`` are ``(phi, gam, cy, dy, cu, du)`` with the candidates last (``phi`` (n, n, G),
    or (NC, 1, G) for a modal form: `tuning.modal`); ``scalars`` are ``dt, norm, band,
    k_load``; ``out`` (N_OUT, G) and the trajectories ``ys``, ``us`` ((G, K+1), or (0, 0))
    are filled.
    """
    n, m = mats[1].shape[:2]
    G = out.shape[1]
    for lo, hi, block in kern.spans(G):
        # one call per block width, candidates first in memory
        o = out if (lo, hi) == (0, G) else np.empty((kern.N_OUT, hi - lo))
        _interruptible(
            kern.kernel(n, block, m, modal=in_modal),
            *(np.ascontiguousarray(a[..., lo:hi]) for a in mats),
            w,
            r,
            *scalars,
            o,
            ys[lo:hi] if ys.size else ys,
            us[lo:hi] if us.size else us,
        )
        if o is not out:
            out[:, lo:hi] = o


def _steps(value: float, dt: float, key: str, unit: str = "the step dt") -> int:
    """``value / dt`` as a whole number of steps; a ConfigError naming the nearest valid values."""
    k = value / dt
    n = round(k)
    if abs(k - n) > 1e-9 * max(1.0, abs(k)) or (value > 0 and n == 0):
        lo, hi = np.floor(k) * dt, max(np.ceil(k), 1.0) * dt
        raise ConfigError(
            f"{key} = {value:.12g} s is not a multiple of {unit} = {dt:.12g} s, which the "
            f"sampled-data loop needs to be exact; use {lo:.10g} or {hi:.10g}"
        )
    return int(n)


#: most controller periods a dead time may span (the linearised digital loop's state holds one
#: per period: its eigenvalues cost (n + q)³ per candidate; 400: ~0.1 s per candidate)
MAX_DELAY_STEPS = 400


def sample_period(loop: Loop, pid: PID, scenario: Scenario) -> tuple[int, int]:
    """The digital controller's period and the dead time, in steps of the scenario.

    Returns
    -------
    (m, d) : (int, int)
        ``h = m·dt`` (the controller's ``sample_time``, default dt) and ``L = d·dt``.

    Raises
    ------
    ConfigError
        If the sample time or the dead time is not a multiple of the step, or the dead time
        not a multiple of the sample time.
    """
    dt = scenario.dt
    if pid.sample_time is not None and pid.sample_time < dt * (1 - 1e-9):
        raise ConfigError(
            f"sample_time = {pid.sample_time:g} s is below the scenario's step dt = {dt:g} s; "
            f"use a multiple of it (e.g. {dt:g}), or a smaller dt"
        )
    for key, value in (("sample_time", pid.sample_time), ("plant.delay", loop.delay)):
        if value is not None and value >= scenario.horizon:
            raise ConfigError(
                f"{key} = {value:.12g} s is not shorter than the horizon {scenario.horizon:g} s "
                f"of scenario {scenario.name!r}: the controller would never act on the plant "
                "within it; give a shorter one or a longer horizon"
            )
    m = 1 if pid.sample_time is None else _steps(pid.sample_time, dt, "sample_time")
    d = _steps(loop.delay, dt, "plant.delay")
    if d // m > MAX_DELAY_STEPS:
        raise ConfigError(
            f"plant.delay = {loop.delay:g} s is {d // m} sample times of the controller, more "
            f"than {MAX_DELAY_STEPS}: the stability check of every candidate would take a "
            "matrix of that size; give the controller a longer sample_time (or the scenario "
            "a longer dt)"
        )
    if d % m:
        _steps(loop.delay, m * dt, "plant.delay", "the controller's sample_time")
    return m, d


def _digital_unstable(
    phi: Array, gam: Array, C: Array, D: Array, ctrl: Array, q: int
) -> NDArray[np.bool_]:
    """Which candidates' linearised digital loop (limits removed) has an eigenvalue |λ| > 1.

    At the controller's instants j (period h): the process ``x' = Φh x + Γh a``, the
    measurement ``ym = Cm x + Dm a_prev`` (taken before the controller acts), the PID of
    `PID.digital` with ``r = 0``, and a delay line of ``q`` controller periods. States
    ``[x, I, D_prev, ym_prev, c_{j−1} … c_{j−q}, a_prev]``. The threshold ``1 + 1e-9`` lets the
    integrator-free PID's unused modes and exact cancellations count as not unstable.
    """
    S = ctrl.shape[1]
    n = phi.shape[0]
    iI, iD, iY, iC = n, n + 1, n + 2, n + 3
    iA = iC + q
    nz = iA + 1
    kp, ki, ad, bd = ctrl[0], ctrl[1], ctrl[2], ctrl[3]
    ym = np.zeros(nz)
    ym[:n] = C[2]
    ym[iA] = D[2, 0]
    ym = np.broadcast_to(ym, (S, nz))
    v = -(kp + bd)[:, None] * ym
    v[:, iI] += 1.0
    v[:, iD] += ad
    v[:, iY] += bd
    a = v.copy() if q == 0 else np.broadcast_to(np.eye(nz)[iC + q - 1], (S, nz))
    M = np.zeros((S, nz, nz))
    M[:, :n, :n] = phi
    M[:, :n, :] += gam[None, :, 0, None] * a[:, None, :]
    M[:, iI, :] = -ki[:, None] * ym
    M[:, iI, iI] += 1.0
    M[:, iD, :] = v + (kp[:, None] * ym)  # D_j = v_j − P_j − I_j
    M[:, iD, iI] -= 1.0
    M[:, iY, :] = ym
    if q:
        M[:, iC, :] = v
        for i in range(1, q):
            M[:, iC + i, iC + i - 1] = 1.0
    M[:, iA, :] = a
    bad = ~np.all(np.isfinite(M), axis=(1, 2))
    ok = np.flatnonzero(~bad)
    if ok.size:
        lam = np.linalg.eigvals(M[ok])
        bad[ok] = ~np.all(np.isfinite(lam), axis=1) | (np.max(np.abs(lam), axis=1) > 1 + 1e-9)
    return bad


def _run_sampled(
    loop: Loop,
    scenario: Scenario,
    pid: PID,
    K: Array,
    trajectories: bool,
    command: bool = False,
) -> tuple[Array, ...]:
    """Step a batch of digital PIDs through the scenario (the sampled-data path).

    Returns (criteria array, stable, y, u) as `_run_batch`. With ``command``, ``u`` (its
    trajectory and its criteria) is the command ``a_k`` the process receives (after the
    limits and the dead time) instead of the actuator's force: the process, linear, can then
    be replayed exactly (`tuning.ride`).
    """
    S = K.shape[0]
    m, d = sample_period(loop, pid, scenario)
    dt = scenario.dt
    proc = loop.process()
    n = proc.A.shape[0]
    ex = scenario.exogenous()
    r = scenario.reference()
    r_final = float(r[-1])
    norm = r_final if r_final != 0.0 else 1.0
    ctrl = pid.digital(K, m * dt)
    with np.errstate(over="ignore", invalid="ignore"):
        sub = Batch(
            proc.A[None],
            proc.B[None],
            proc.C[None, 0],
            proc.D[None, 0],
            proc.C[None, 1],
            proc.D[None, 1],
        )
        phi_h, gam_h = discretise(sub, m * dt)
        bad = _digital_unstable(phi_h[0], gam_h[0], proc.C, proc.D, ctrl, d // m)
        phi, gam = discretise(sub, dt)
    good = np.flatnonzero(~bad)
    K1 = ex.shape[0]
    res = _Outputs(S, good, K1, trajectories)
    steady = np.zeros(0)
    if good.size:
        G = good.size
        w = np.zeros((K1, 2))
        w[:, 0] = ex[:, 1]
        w[d:, 1] = ex[: K1 - d, 2]  # the load reaches the plant after the dead time too

        def vec(a: Array) -> Array:
            return np.array(a, dtype=float, order="C")  # a fresh, writeable copy

        low, high = loop.limits if loop.limits is not None else (-np.inf, np.inf)
        dmax = np.inf if loop.rate_limit is None else loop.rate_limit * m * dt
        C, D = proc.C, proc.D
        if command:  # u_k = a_k
            C, D = C.copy(), D.copy()
            C[1], D[1] = 0.0, [1.0, 0.0, 0.0]
        _interruptible(
            kern.sampled(n, kern.block_size(G)),
            vec(phi[0]),
            vec(gam[0][:, 0]),
            vec(gam[0][:, 1:]),
            vec(C[0]),
            float(D[0, 0]),
            vec(D[0, 1:]),
            vec(C[1]),
            float(D[1, 0]),
            vec(D[1, 1:]),
            vec(C[2]),
            float(D[2, 0]),
            vec(D[2, 1:]),
            np.ascontiguousarray(ctrl[:, good]),
            _readonly(w),
            _readonly(r),
            _readonly(ex[:, 3]),
            np.array([low, high, dmax]),
            pid.aw_code,
            d,
            m,
            *res.tail(scenario, norm),
        )
        with np.errstate(over="ignore", invalid="ignore"):
            steady = _sampled_steady_state(loop, pid, K[good], _at_rest(ex[-1], scenario))
    return res.done(steady, bad)


def _criteria(raw: Array, stable: NDArray[np.bool_], scenario: Scenario) -> dict[str, Array]:
    """Turn the kernel's raw rows into named criteria in the units of `Response`.

    ``raw`` holds the kernel's rows, then ``y(∞)``, then ``∫ u² dt`` of the noise-only run.
    """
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
            "steady_state_error": r_final - raw[-2],
            "final_value": raw[kern.YFINAL],
            "steady_state": raw[-2],
            "ise": raw[kern.ISE],
            "iae": raw[kern.IAE],
            "itse": raw[kern.ITSE],
            "itae": raw[kern.ITAE],
            "max_force": raw[kern.UMAX],
            "iae_load": raw[kern.IAE_LOAD] if scenario.has_load else nan.copy(),
            "u_noise_rms": np.sqrt(raw[-1] / scenario.horizon) if scenario.has_noise else nan,
        }
    for v in c.values():
        v[~stable] = np.inf
    return c


def sampled(loop: Loop, controller: Controller | None) -> bool:
    """Whether this controller on this loop runs on the sampled-data path.

    A loop with limits or dead time does, and so does a PID given a ``sample_time``.
    """
    if isinstance(controller, PID) and controller.sample_time is not None:
        return True
    if is_baseline(controller):  # a linear design, evaluated without the limits
        return False
    return not loop.linear


def is_baseline(controller: object) -> bool:
    """Whether the controller is a baseline of `tuning.baselines`: it closes its own loop."""
    return hasattr(controller, "closed") and not isinstance(controller, PID | IMC)


def batches(loop: Loop, controller: Controller, K: Array | None) -> list[tuple[Array, Batch]]:
    """The closed-loop batches of a set of candidates, one per controller structure.

    Returns
    -------
    list of (indices, Batch)
        ``indices`` into the rows of ``K`` (all of ``[0]`` for an IMC).
    """
    if isinstance(controller, IMC):
        block = controller.block(loop.plant, loop.actuator, loop.sensor)
        return [(np.array([0]), loop.closed(block))]
    if is_baseline(controller):
        return [(np.array([0]), controller.closed(loop, ignore_limits=True))]
    K = np.atleast_2d(np.asarray(K, dtype=float))
    out = []
    for idx in structure_groups(K):
        block: Block = controller.block(K[idx])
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
        w = scenario.inputs()
        d = _steps(loop.delay, scenario.dt, "plant.delay")
        if d:  # the force reaches the plant after its dead time (exact: whole steps)
            w = np.array(w)
            w[:, 0] = np.concatenate([np.zeros(min(d, w.shape[0])), w[: max(w.shape[0] - d, 0), 0]])
        raw, stable, y, u = _run_batch(loop.open(), scenario, traj, w)
        return np.vstack([raw, np.full((1, raw.shape[1]), np.nan)]), stable, y, u
    raw, stable, y, u = _closed_loop(loop, scenario, controller, K, traj)
    extra = np.full((1, raw.shape[1]), np.nan)
    if scenario.has_noise:
        quiet = replace(scenario, setpoint=constant(0.0), road=constant(0.0), load=None)
        extra[0] = _closed_loop(loop, quiet, controller, K, False)[0][kern.USQ]
    return np.vstack([raw, extra]), stable, y, u


def _closed_loop(
    loop: Loop, scenario: Scenario, controller: Controller, K: Array | None, traj: bool
) -> tuple[Array, NDArray[np.bool_], Array | None, Array | None]:
    """The closed loop on its path: the kernel's rows and ``y(∞)``, stability, trajectories."""
    if sampled(loop, controller):
        if isinstance(controller, IMC):
            raise ConfigError(
                "an IMC runs only in a linear loop (no actuator limits, no dead time); use a "
                "PID with anti_windup for a loop with limits or dead time"
            )
        K = np.atleast_2d(np.asarray(K, dtype=float))
        return _run_sampled(loop, scenario, controller, K, traj)
    columns = _columns(scenario)
    w = np.ascontiguousarray(scenario.exogenous()[:, columns])
    with np.errstate(over="ignore", invalid="ignore"):  # overflowing gains: flagged unstable
        groups = batches(loop, controller, K)
    S = sum(idx.size for idx, _ in groups)
    raw = np.empty((kern.N_OUT + 1, S))
    stable = np.empty(S, dtype=bool)
    K1 = scenario.n_steps + 1
    y = np.empty((S, K1)) if traj else None
    u = np.empty((S, K1)) if traj else None
    for idx, batch in groups:
        r_, s_, y_, u_ = _run_batch(batch.select(columns), scenario, traj, w)
        raw[:, idx] = r_
        stable[idx] = s_
        if traj:
            y[idx] = y_
            u[idx] = u_
    return raw, stable, y, u


def _default_backend() -> bool:
    """Whether joblib's backend here is its default, loky (not one the caller configured)."""
    from joblib._parallel_backends import LokyBackend
    from joblib.parallel import get_active_backend

    return isinstance(get_active_backend()[0], LokyBackend)


#: the warm-up task of the worker processes, per number of workers (see `_shared`)
_WARMING: dict[int, Any] = {}

#: how long idle worker processes live, s (joblib's own default for its loky workers)
WORKER_IDLE_S = 300.0


def _shared(
    args: tuple[Loop, Scenario, Controller], K: Array, parts: list[Array], traj: bool
) -> list[tuple[Array, NDArray[np.bool_], Array | None, Array | None]]:
    """Score the chunks ``parts`` of ``K``: the first in this process, the others in workers.

    This process scores a chunk itself instead of waiting idle, so ``n`` chunks need only
    ``n − 1`` worker processes. On Linux they are forked from this process
    (`tuning.backend.local_pool`) and score from the first batch on. Elsewhere they are
    loky's reusable executor (the one joblib's default backend uses), whose workers take
    about a second to start (a fresh interpreter imports the package and loads the
    kernels): until they have finished a first small warm-up task, every chunk is scored
    here and the workers start in the background. The loop, scenario and controller go to a
    worker pickled once per batch and are unpickled there once per run
    (`tuning.backend.call_packed`). Every chunk runs `_simulate_serial` wherever it runs, so
    the numbers do not depend on where.

    Raises
    ------
    joblib.externals.loky.process_executor.TerminatedWorkerError or BrokenProcessPool
        When a worker died (also one that died warming up): the caller may retry the batch.
    """
    n = len(parts) - 1
    pool: backend.Forked | backend.Pooled | None = backend.local_pool(n)
    if pool is None:
        executor = _warm_loky(args, K, parts)
        if executor is None:  # not warm yet: all here
            return [_simulate_serial(*args, K[np.concatenate(parts)], traj)]
        pool = backend.Pooled(executor)
    with pool.lock:  # one batch at a time on a pool (threads of this process take turns)
        fresh = not pool.started
        if fresh:
            _load_kernels(*args, len(parts[1]))  # before the fork: the workers inherit them
        key, blob = backend.packed(args)
        try:
            for j, p in enumerate(parts[1:]):
                pool.send(j, backend.call_packed, _simulate_serial, key, blob, K[p], traj)
            t0 = time.perf_counter()
            res = [_simulate_serial(*args, K[parts[0]], traj)]
            seconds = [time.perf_counter() - t0]
            for j in range(n):
                r_, s_ = pool.receive(j)
                res.append(r_)
                seconds.append(s_)
        except BaseException:
            if isinstance(pool, backend.Pooled):
                pool.cancel()
            # a worker died, or the run is interrupted: end the forked workers (a worker may
            # be in the middle of a long chunk); the next batch forks new ones
            backend.drop_local_pool(n, pool)
            raise
    if not fresh:  # (the first batch of new workers pays for their start)
        backend.measured(len(parts), [len(p) for p in parts], seconds)
    return res


def _load_kernels(loop: Loop, scenario: Scenario, controller: Controller, batch: int) -> None:
    """Load in this process the kernel variants chunks of ``batch`` candidates will use.

    Not the one-lane variants of a single response (about 10 ms each): a chunk does not use
    them. A failure here is not an error: the variant is then loaded where it is first used.
    """
    try:
        found = kern.variants(loop, tuned=controller, batch=batch, m=len(_columns(scenario)))
        kern.load([v for v in found if v[2] > 1])
    except Exception:  # noqa: BLE001  (an optimisation: the chunk loads what it needs)
        pass


def _warm_loky(args: tuple[Loop, Scenario, Controller], K: Array, parts: list[Array]) -> Any | None:
    """Loky's executor for ``len(parts) − 1`` workers once they are warm, else None.

    The first call submits the warm-up task (a few candidates of the batch, enough lanes for
    the kernel variant the chunks use); later calls return the executor once it is done.
    """
    # joblib's own getter of loky's reusable executor: the executor it returns is the one a
    # later joblib Parallel reuses (a comparison's cells), with the temporary-folder manager
    # joblib expects on it; loky's bare getter makes one joblib then fails on
    from joblib.executor import get_memmapping_executor

    n = len(parts) - 1
    # max_nbytes=None: no arrays dumped to memory-mapped files per call (the batches are
    # small; writing them out made two processes slower than one)
    executor = get_memmapping_executor(n, timeout=WORKER_IDLE_S, max_nbytes=None)
    owner, warm = _WARMING.get(n, (None, None))
    died = warm is not None and warm.done() and warm.exception() is not None
    if owner is not executor or died:
        # new workers (the first batch, or the executor was replaced after a worker died)
        small = K[parts[1][:16]]
        _WARMING[n] = (executor, executor.submit(_simulate_serial, *args, small, False))
        if died:  # the warm-up's worker died: say so, as for a batch
            raise warm.exception()
        warm = _WARMING[n][1]
    return executor if warm.done() else None


def simulate(
    loop: Loop,
    scenario: Scenario,
    controller: Controller | None = None,
    K: Array | None = None,
    *,
    trajectories: bool = False,
    n_jobs: int = 1,
    min_chunk: int = 64,
    ride: bool = False,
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
        Processes scoring the batch: this one and ``n_jobs − 1`` workers (see `_shared`;
        with a joblib backend the caller configured, such as Dask, ``n_jobs`` chunks go
        to it). The batch is split in chunks of at least ``min_chunk`` candidates, and
        scored in-process when it is smaller than that.
    min_chunk : int
        Smallest chunk worth sending to a worker.
    ride : bool
        Also compute the ride criteria (`tuning.ride`: comfort, road holding, travel) where
        they are defined: a quarter car on a road that is not flat.

    Returns
    -------
    Response
    """
    fixed = isinstance(controller, IMC) or is_baseline(controller)  # no gains: S = 1
    S = 1 if (K is None or fixed) else np.atleast_2d(K).shape[0]
    n_chunks = max(1, min(n_jobs, S // max(min_chunk, 1)))
    if n_chunks == 1 or scenario.open_loop or fixed:
        raw, stable, y, u = _simulate_serial(loop, scenario, controller, K, trajectories)
    else:
        K = np.atleast_2d(np.asarray(K, dtype=float))
        args = (loop, scenario, controller)
        if _default_backend():
            res = _shared(args, K, backend.split(S, n_chunks), trajectories)
        else:  # a backend the caller chose (Dask): every chunk goes to it
            parts = np.array_split(np.arange(S), n_chunks)
            res = Parallel(n_jobs=n_chunks)(
                delayed(_simulate_serial)(*args, K[p], trajectories) for p in parts
            )
        raw = np.concatenate([r_[0] for r_ in res], axis=1)
        stable = np.concatenate([r_[1] for r_ in res])
        y = np.concatenate([r_[2] for r_ in res]) if trajectories else None
        u = np.concatenate([r_[3] for r_ in res]) if trajectories else None
    w = scenario.inputs()
    crit = _criteria(raw, stable, scenario)
    if ride:
        from tuning import ride as ride_criteria

        if ride_criteria.applies(loop, scenario):
            crit.update(ride_criteria.criteria(loop, scenario, controller, K, stable))
    return Response(
        t=scenario.time(),
        r=scenario.reference(),
        road=w[:, 1],
        stable=stable,
        criteria=crit,
        y=y,
        u=u,
        force=w[:, 0] if scenario.open_loop else None,
    )
