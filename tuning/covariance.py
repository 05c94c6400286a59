"""Exact second-order analysis of batched linear loops: covariances and quadratic criteria.

Two closed forms that need no time stepping, batched over S candidates.

`stationary_covariance`
    The stationary state covariance ``P`` of ``dx = A x dt + G dβ`` driven by white noise of
    intensity ``q``: the solution of the Lyapunov equation ``A P + P Aᵀ + G q Gᵀ = 0``.
    `rms` turns it into the RMS of output rows.

`quadratic_criteria`
    ISE ``∫₀ᵀ e² dt`` and ITSE ``∫₀ᵀ t e² dt`` of ``e = r − y``, exactly in continuous time,
    for a linear `tuning.loop.Batch` driven by a scenario's piecewise-constant inputs. The
    time-stepping kernel integrates the same criteria by the trapezoid rule over its samples
    (error O(dt²)); these are the values it converges to.

Derivation of `quadratic_criteria`
----------------------------------
Between two switching instants the inputs hold a constant ``w`` and the set-point a constant
``r``. With the equilibrium ``x_ss = −A⁻¹ B w`` and the deviation ``d = x(t_j) − x_ss`` at the
start ``t_j`` of a segment of length ``h``, for ``0 ≤ τ ≤ h``::

    x(t_j + τ) = x_ss + e^{Aτ} d,      e(t_j + τ) = ε − c e^{Aτ} d,

with ``c = Cy`` and the constant part ``ε = r − c x_ss − Dy w``. Squared and integrated::

    ∫₀ʰ e² dτ   = ε² h − 2 ε c ∫₀ʰ e^{Aτ} dτ d + dᵀ W₀(h) d,
    ∫₀ʰ τ e² dτ = ε² h²/2 − 2 ε c ∫₀ʰ τ e^{Aτ} dτ d + dᵀ W₁(h) d,

where ``W_k(h) = ∫₀ʰ τᵏ e^{Aᵀτ} cᵀc e^{Aτ} dτ``. For a stable ``A`` every piece has a closed
form in terms of ``Φ = e^{Ah}`` and the end deviation ``d' = Φ d`` (which the propagation
needs anyway, ``x(t_{j+1}) = x_ss + d'``):

- ``c ∫₀ʰ e^{Aτ} dτ d = g (d' − d)`` with ``g = c A⁻¹``;
- ``c ∫₀ʰ τ e^{Aτ} dτ d = h g d' − g₂ (d' − d)`` with ``g₂ = c A⁻²`` (by parts);
- ``dᵀ W₀ d = dᵀ P₀ d − d'ᵀ P₀ d'``, where ``Aᵀ P₀ + P₀ A + cᵀc = 0``
  (``W₀(h) = P₀ − Φᵀ P₀ Φ``: the infinite integral minus its tail from ``h`` on);
- ``dᵀ W₁ d = dᵀ P₁ d − d'ᵀ (P₁ + h P₀) d'``, where ``Aᵀ P₁ + P₁ A + P₀ = 0``
  (``P₁ = ∫₀^∞ τ e^{Aᵀτ} cᵀc e^{Aτ} dτ``, and the tail from ``h`` on is
  ``Φᵀ (P₁ + h P₀) Φ``).

With ``t = t_j + τ``, ``∫ t e² = t_j ∫ e² + ∫ τ e²``. So two Lyapunov equations per
candidate and one ``n × n`` exponential per distinct segment length give both criteria.

The modal path (the default)
----------------------------
All of it follows from one eigendecomposition ``A = V Λ V⁻¹`` per candidate, batched over the
candidates. In modal coordinates ``z = V⁻¹ x`` the loop is ``dz/dt = Λ z + b̂ w`` with
``b̂ = V⁻¹ B`` and ``e = r − ĉ z − Dy w`` with ``ĉ = c V``, so that

- the equilibrium is ``ẑ_ss = −Λ⁻¹ b̂ w``, and ``c x_ss = −Re Σᵢ ĉᵢ b̂ᵢ w / λᵢ``;
- the propagation over a segment is diagonal: ``δ' = e^{Λh} δ`` for ``δ = z − ẑ_ss``, one
  complex exponential per mode and segment, no matrix exponential;
- with ``uᵢ = ĉᵢ δᵢ`` (so that ``c d = Re Σ u``), ``g d = Σᵢ uᵢ / λᵢ`` and
  ``g₂ d = Σᵢ uᵢ / λᵢ²``;
- the Lyapunov solutions are explicit: ``Vᴴ P₀ V = P̂₀`` with ``P̂₀ᵢⱼ = −ĉ̄ᵢ ĉⱼ / (λ̄ᵢ + λⱼ)``
  and ``Vᴴ P₁ V = P̂₁`` with ``P̂₁ᵢⱼ = −P̂₀ᵢⱼ / (λ̄ᵢ + λⱼ)``, so that ``dᵀ P₀ d = −uᴴ M u`` and
  ``dᵀ P₁ d = uᴴ (M ∘ M) u`` with the Hermitian Cauchy matrix ``Mᵢⱼ = 1 / (λ̄ᵢ + λⱼ)``.

``A`` is real: a conjugate pair of modes has conjugate ``ĉ``, ``b̂`` and ``δ``, and is
propagated once (`_modal_segments`). The rounding grows with the condition ``κ(V)`` of the
eigenvectors (a nearly defective ``A`` has an ill-conditioned ``V``); `quadratic_criteria`
states the rule by which a candidate takes the modal path or the equilibrium/Lyapunov form
above (then one ``expm`` per distinct segment length).

A candidate with a mode on the imaginary axis (counted as not unstable by
`tuning.simulation.unstable`, e.g. an IMC's exact cancellation of an integrator) has no
equilibrium and no ``P₀``; it is integrated by Van Loan's method instead, on the state
augmented with the held inputs, ``ξ = [x; w]``, ``dξ/dt = F ξ``, ``F = [[A, B], [0, 0]]``,
``e = H ξ``: the exponential of the block matrix ``[[−Fᵀ, I, 0], [0, −Fᵀ, HᵀH], [0, 0, F]] h``
has the blocks ``E₃₃ = e^{Fh}``, ``E₃₃ᵀ E₂₃ = ∫₀ʰ e^{Fᵀτ} HᵀH e^{Fτ} dτ`` and ``E₃₃ᵀ E₁₃ =
∫₀ʰ (h − τ) e^{Fᵀτ} HᵀH e^{Fτ} dτ`` (Van Loan, *Computing integrals involving the matrix
exponential*, IEEE TAC 23, 1978), which give both weighted integrals for any ``A``.
"""

from __future__ import annotations

import threading
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import expm, solve_continuous_lyapunov

from tuning.errors import ConfigError
from tuning.loop import INPUTS, Batch
from tuning.modal import DECAY, modal_basis
from tuning.scenario import Scenario
from tuning.simulation import unstable

Array = NDArray[np.float64]

Method = Literal["eig", "schur"]

#: the Lyapunov solver `stationary_covariance` uses. "schur": scipy's Bartels–Stewart
#: (`scipy.linalg.solve_continuous_lyapunov`) candidate by candidate; "eig": one batched
#: eigendecomposition for all candidates (a diagonal Sylvester solve), falling back to "schur"
#: for a candidate whose residual shows the eigenvectors were too ill-conditioned. Chosen by
#: ``benchmarks/covariance_speed.py`` (S = 256, n = 16, one core: "eig" 1.06-1.19x faster
#: than "schur" over two runs, the results equal to 5e-15 relative; its JSON, ``lyapunov``).
METHOD: Method = "eig"


#: the relative rounding the modal path of `quadratic_criteria` may add to the criteria. A
#: candidate takes that path when ``n · eps · κ₁(V) <= MODAL_RTOL``
#: (see `tuning.modal.modal_basis`).
#: Chosen from the accuracy the project needs of them: the tightest tolerance a test puts on an
#: exact criterion is that of python-control's 40,001-sample reference, its rounding N · eps =
#: 9e-12 plus Simpson's error, 1e-11 relative in all (tests/test_covariance.py)
MODAL_RTOL = 1e-11

#: backward error an eigendecomposition-based solution may have, in units of
#: ``n · eps · (2 ‖A‖ ‖P‖ + ‖Q‖)`` (Frobenius norms), before the candidate is re-solved by Schur
RESIDUAL = 100.0

#: the largest array, in bytes, `_modal_criteria` keeps from one call to the next (per thread)
WORKSPACE_BYTES = 1 << 24


class _Workspace(threading.local):
    """Arrays the modal path keeps from one call to the next, one set per thread.

    Its large temporaries (the modes over the segments: J x G·n complex numbers, 0.6 MB on
    the paper's scenario 2 at S = 256) would otherwise be new memory at every call, which the
    allocator takes from and returns to the system: on the development VM each fresh MB cost
    about 0.5 ms in page faults, more than the arithmetic done on it. Kept: at most
    `WORKSPACE_BYTES` an array, a handful of arrays.
    """

    def __init__(self) -> None:
        self.arrays: dict[str, Array] = {}

    def get(self, name: str, shape: tuple[int, ...], dtype: type = float) -> Array:
        """An uninitialised array of ``shape``, the same memory as the last one of ``name``."""
        size = int(np.prod(shape))
        buf = self.arrays.get(name)
        if buf is None or buf.size < size or buf.dtype != np.dtype(dtype):
            buf = np.empty(size, dtype)
            if buf.nbytes <= WORKSPACE_BYTES:
                self.arrays[name] = buf
        return buf[:size].reshape(shape)


_WORK = _Workspace()


def _decaying(A: Array) -> NDArray[np.bool_]:
    """Which systems of ``A`` (S, n, n) have every eigenvalue strictly in the left half-plane.

    Unstable systems (`tuning.simulation.unstable`, which also catches non-finite matrices)
    and systems with a mode on the imaginary axis (within `DECAY`) are not.
    """
    ok = ~unstable(A)
    idx = np.flatnonzero(ok)
    if idx.size and A.shape[1]:
        lam = np.linalg.eigvals(A[idx])
        scale = np.maximum(1.0, np.max(np.abs(lam), axis=1))
        ok[idx] = np.max(lam.real, axis=1) < -DECAY * scale
    return ok


def _balance(A: Array) -> Array:
    """Diagonal scalings ``d`` (S, n), powers of 2, that balance each of the finite ``A`` (S, n, n).

    Osborne's iteration as LAPACK's ``gebal`` does it (without permutations), for all
    candidates at once: ``D⁻¹ A D`` with ``D = diag(d)`` has rows and columns of comparable
    norms. The closed loops mix states of very different scales (metres, newtons, a gain of
    1e5 N/m): balancing takes the condition of the quarter car's ``A`` from 1e9 to 3e3 and
    makes the Lyapunov and exponential computations accurate to rounding of the balanced
    problem. Powers of 2 scale without rounding.
    """
    S, n, _ = A.shape
    M = np.abs(A)
    M[:, np.arange(n), np.arange(n)] = 0.0
    d = np.ones((S, n))
    for _ in range(100):
        changed = False
        for i in range(n):
            c = M[:, :, i].sum(axis=1)
            r = M[:, i, :].sum(axis=1)
            ok = (c > 0) & (r > 0) & np.isfinite(c) & np.isfinite(r)
            with np.errstate(divide="ignore", invalid="ignore"):
                f = np.where(ok, np.exp2(np.round(0.5 * np.log2(r / c))), 1.0)
                f = np.where(ok & (c * f + r / f < 0.95 * (c + r)), f, 1.0)
            if np.any(f != 1.0):
                changed = True
                M[:, :, i] *= f[:, None]
                M[:, i, :] /= f[:, None]
                d[:, i] *= f
        if not changed:
            break
    return d


def _lyap_schur(A: Array, Q: Array) -> Array:
    """``A P + P Aᵀ + Q = 0`` candidate by candidate (scipy's Bartels–Stewart)."""
    P = np.empty_like(Q)
    for s in range(A.shape[0]):
        P[s] = solve_continuous_lyapunov(A[s], -Q[s])
    return 0.5 * (P + P.transpose(0, 2, 1))


def _lyap_eig(A: Array, Q: Array) -> Array:
    """``A P + P Aᵀ + Q = 0`` for all candidates through one batched eigendecomposition.

    With ``A = V Λ V⁻¹``: ``P = V P̃ Vᴴ`` with ``P̃_ij = −Q̃_ij / (λ_i + λ̄_j)`` and ``Q̃ = V⁻¹ Q
    V⁻ᴴ``. Its accuracy degrades with the condition of ``V``: a candidate whose residual exceeds
    `RESIDUAL` times the rounding of a backward-stable solver is solved again by `_lyap_schur`.
    """
    n = A.shape[1]
    lam, V = np.linalg.eig(A)
    ok = np.all(np.isfinite(lam), axis=1) & np.all(np.isfinite(V), axis=(1, 2))
    P = np.zeros_like(Q)
    bad = ~ok
    idx = np.flatnonzero(ok)
    if idx.size:
        with np.errstate(all="ignore"):
            Vi = np.linalg.inv(V[idx])
            Qt = Vi @ Q[idx] @ Vi.conj().transpose(0, 2, 1)
            Pt = -Qt / (lam[idx, :, None] + lam[idx, None, :].conj())
            Pi = (V[idx] @ Pt @ V[idx].conj().transpose(0, 2, 1)).real
            Pi = 0.5 * (Pi + Pi.transpose(0, 2, 1))
            Ai = A[idx]
            R = Ai @ Pi + Pi @ Ai.transpose(0, 2, 1) + Q[idx]
            size = 2.0 * np.linalg.norm(Ai, axis=(1, 2)) * np.linalg.norm(Pi, axis=(1, 2))
            size += np.linalg.norm(Q[idx], axis=(1, 2))
            tol = RESIDUAL * n * np.finfo(float).eps * size
            good = np.isfinite(size) & (np.linalg.norm(R, axis=(1, 2)) <= tol)
        P[idx] = Pi
        bad[idx[~good]] = True
    redo = np.flatnonzero(bad)
    if redo.size:
        P[redo] = _lyap_schur(A[redo], Q[redo])
    return P


def lyapunov(A: ArrayLike, Q: ArrayLike, *, method: Method | None = None) -> Array:
    """The solution ``P`` of ``A P + P Aᵀ + Q = 0`` for a batch of stable ``A``.

    Parameters
    ----------
    A : (S, n, n) array_like
    Q : (S, n, n) or (n, n) array_like
        Symmetric.
    method : {"eig", "schur"}, optional
        The solver (default `METHOD`).

    Returns
    -------
    (S, n, n) ndarray
        Symmetric; all +inf for a candidate whose ``A`` is not strictly stable (no unique
        solution that is the integral ``∫₀^∞ e^{Aτ} Q e^{Aᵀτ} dτ``), never NaN.
    """
    A = np.asarray(A, dtype=float)
    if A.ndim != 3 or A.shape[1] != A.shape[2]:
        raise ConfigError(f"A must be a batch of square matrices, (S, n, n) (got {A.shape})")
    S, n, _ = A.shape
    Q = np.broadcast_to(np.asarray(Q, dtype=float), (S, n, n))
    method = METHOD if method is None else method
    if method not in ("eig", "schur"):
        raise ConfigError(f"method must be 'eig' or 'schur' (got {method!r})")
    P = np.full((S, n, n), np.inf)
    good = np.flatnonzero(_decaying(A) & np.all(np.isfinite(Q), axis=(1, 2)))
    if good.size:
        solve = _lyap_eig if method == "eig" else _lyap_schur
        d = _balance(A[good])  # solved for D⁻¹ A D, D⁻¹ Q D⁻¹; P = D P̃ D
        Ab = A[good] * d[:, None, :] / d[:, :, None]
        Qb = Q[good] / d[:, :, None] / d[:, None, :]
        P[good] = solve(Ab, Qb) * d[:, :, None] * d[:, None, :]
    P[~np.all(np.isfinite(P), axis=(1, 2))] = np.inf
    return P


def stationary_covariance(
    A: ArrayLike, G: ArrayLike, q: ArrayLike, *, method: Method | None = None
) -> Array:
    """Stationary state covariance of ``dx = A x dt + G dβ`` for a batch of systems.

    ``β`` is a Wiener process of incremental covariance ``q dt``: ``G ξ`` with white noise
    ``ξ``, ``E[ξ(t) ξ(s)ᵀ] = q δ(t − s)``. The covariance is the solution of
    ``A P + P Aᵀ + G q Gᵀ = 0``.

    Parameters
    ----------
    A : (S, n, n) array_like
        State matrices, 1/s.
    G : (S, n, k) or (n, k) array_like
        Noise input columns, units of x per unit of ξ.
    q : (k,) or (k, k) array_like
        Intensity of ξ (a vector: independent components), units of ξ² · s.
    method : {"eig", "schur"}, optional
        The Lyapunov solver (default `METHOD`).

    Returns
    -------
    P : (S, n, n) ndarray
        Units of x²; all +inf for a candidate that is unstable (`tuning.simulation.unstable`)
        or has a mode on the imaginary axis (no stationary covariance), never NaN.

    Raises
    ------
    ConfigError
        If the shapes do not fit or ``q`` is not a covariance.
    """
    A = np.asarray(A, dtype=float)
    if A.ndim != 3 or A.shape[1] != A.shape[2]:
        raise ConfigError(f"A must be a batch of square matrices, (S, n, n) (got {A.shape})")
    S, n, _ = A.shape
    G = np.asarray(G, dtype=float)
    if G.ndim == 2:
        G = G[None]
    if G.ndim != 3 or G.shape[1] != n or G.shape[0] not in (1, S):
        raise ConfigError(f"G must be (S, n, k) or (n, k) with n = {n}, S = {S} (got {G.shape})")
    k = G.shape[2]
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        q = np.diag(q)
    if q.shape != (k, k):
        raise ConfigError(f"q must be ({k},) or ({k}, {k}) for G with k = {k} (got {q.shape})")
    if not np.all(np.isfinite(q)) or np.any(np.linalg.eigvalsh(0.5 * (q + q.T)) < 0):
        raise ConfigError("q must be a finite, symmetric positive semi-definite intensity")
    Q = G @ q @ G.transpose(0, 2, 1)
    return lyapunov(A, np.broadcast_to(Q, (S, n, n)), method=method)


def rms(P: ArrayLike, C: ArrayLike) -> Array:
    """RMS of the outputs ``C x`` for state covariances ``P``: ``sqrt(diag(C P Cᵀ))``.

    Parameters
    ----------
    P : (S, n, n) array_like
        State covariances, units of x² (from `stationary_covariance`).
    C : (S, p, n) or (p, n) array_like
        Output rows, units of the output per unit of x.

    Returns
    -------
    (S, p) ndarray
        Units of the outputs; +inf for a candidate whose ``P`` is not finite.
    """
    P = np.asarray(P, dtype=float)
    C = np.asarray(C, dtype=float)
    if C.ndim == 2:
        C = C[None]
    if P.ndim != 3 or C.ndim != 3 or C.shape[2] != P.shape[1] or C.shape[0] not in (1, P.shape[0]):
        raise ConfigError(
            f"C must be (S, p, n) or (p, n) with the n of P (S, n, n) = {P.shape} (got {C.shape})"
        )
    S = P.shape[0]
    finite = np.all(np.isfinite(P), axis=(1, 2))
    out = np.full((S, C.shape[1]), np.inf)
    Pf = P[finite]
    Cf = np.broadcast_to(C, (S,) + C.shape[1:])[finite]
    var = np.einsum("spn,snm,spm->sp", Cf, Pf, Cf)
    out[finite] = np.sqrt(np.maximum(var, 0.0))  # rounding can make a zero variance < 0
    return out


def _segments(scenario: Scenario) -> tuple[Array, Array, Array]:
    """The segments of constant input of a scenario, in continuous time.

    Returns
    -------
    starts : (J,) ndarray
        Start of each segment, s; the segments end at the next start and at the horizon.
    lengths : (J,) ndarray
        Segment lengths, s.
    w : (J, 4) ndarray
        The inputs `INPUTS` (the force in column 0 in open loop) held over each segment.
    """
    T = float(scenario.horizon)
    first = scenario.force if scenario.open_loop else scenario.setpoint
    signals = [first, scenario.road] + ([scenario.load] if scenario.load is not None else [])
    times = np.concatenate([[0.0]] + [np.asarray(s.times, dtype=float) for s in signals])
    starts = np.unique(times[(times >= 0.0) & (times < T)])
    lengths = np.diff(np.append(starts, T))
    w = np.zeros((starts.size, len(INPUTS)))
    for col, sig in enumerate(signals):
        w[:, col] = sig.sample(starts)
    return starts, lengths, w


def _columns(batch: Batch, scenario: Scenario) -> list[int]:
    """The columns of `INPUTS` the batch's input columns are, checked against the scenario."""
    m = batch.B.shape[2]
    if scenario.open_loop:
        if m != 2:
            raise ConfigError(
                f"an open-loop scenario needs the plant alone (Loop.open: inputs force, road); "
                f"got a batch with {m} inputs"
            )
        return [0, 1]
    if m == len(INPUTS):
        return list(range(m))
    used = [0, 1] + ([2] if scenario.has_load else [])
    if m == len(used):
        return used
    raise ConfigError(
        f"the batch has {m} inputs; quadratic_criteria needs the closed loop's {len(INPUTS)} "
        f"({', '.join(INPUTS)}, as Loop.closed gives them) or the scenario's {len(used)}"
    )


def _lyapunov_criteria(
    sub: Batch, starts: Array, lengths: Array, w: Array, r: Array
) -> tuple[Array, Array]:
    """ISE and ITSE of strictly stable candidates by the equilibrium and Lyapunov closed form.

    ``w`` (J, m) are the batch's inputs per segment and ``r`` (J,) the set-point.
    """
    A, B, c, Dy = sub.A, sub.B, sub.Cy, sub.Dy
    G, n, _ = A.shape
    At = A.transpose(0, 2, 1)
    xss = -np.linalg.solve(A, B @ w.T)  # (G, n, J)
    eps = r[None, :] - np.einsum("gn,gnj->gj", c, xss) - Dy @ w.T  # (G, J)
    P0 = lyapunov(At, c[:, :, None] * c[:, None, :], method=METHOD)
    P1 = lyapunov(At, P0, method=METHOD)
    g = np.linalg.solve(At, c[:, :, None])[..., 0]  # c A⁻¹ as a column of Aᵀ⁻¹ cᵀ
    g2 = np.linalg.solve(At, g[:, :, None])[..., 0]  # c A⁻²
    ise = np.zeros(G)
    itse = np.zeros(G)
    x = np.zeros((G, n))
    phis = {h: expm(A * h) for h in np.unique(lengths)}

    def quad(M: Array, v: Array) -> Array:
        return np.einsum("gi,gij,gj->g", v, M, v)

    for j, (t0, h) in enumerate(zip(starts, lengths, strict=True)):
        d = x - xss[:, :, j]
        d1 = np.einsum("gij,gj->gi", phis[h], d)
        e = eps[:, j]
        gd = np.einsum("gn,gn->g", g, d1 - d)
        i0 = e * e * h - 2.0 * e * gd + quad(P0, d) - quad(P0, d1)
        ti = h * np.einsum("gn,gn->g", g, d1) - np.einsum("gn,gn->g", g2, d1 - d)
        i1 = 0.5 * e * e * h * h - 2.0 * e * ti + quad(P1, d) - quad(P1 + h * P0, d1)
        ise += i0
        itse += t0 * i0 + i1
        x = xss[:, :, j] + d1
    return ise, itse


def _van_loan_criteria(
    sub: Batch, starts: Array, lengths: Array, w: Array, rcol: Array
) -> tuple[Array, Array]:
    """ISE and ITSE of any candidates by Van Loan's block exponential (see the module doc).

    ``rcol`` (m,) picks the set-point out of the inputs (zeros in open loop).
    """
    A, B = sub.A, sub.B
    G, n, m = B.shape
    N = n + m
    F = np.zeros((G, N, N))
    F[:, :n, :n] = A
    F[:, :n, n:] = B
    H = np.concatenate([-sub.Cy, rcol[None, :] - sub.Dy], axis=1)  # e = H ξ
    Ft = F.transpose(0, 2, 1)
    M = np.zeros((G, 3 * N, 3 * N))
    M[:, :N, :N] = -Ft
    M[:, :N, N : 2 * N] = np.eye(N)
    M[:, N : 2 * N, N : 2 * N] = -Ft
    M[:, N : 2 * N, 2 * N :] = H[:, :, None] * H[:, None, :]
    M[:, 2 * N :, 2 * N :] = F
    ise = np.zeros(G)
    itse = np.zeros(G)
    x = np.zeros((G, n))
    blocks = {}
    norm = float(np.max(np.abs(F).sum(axis=1)))  # largest 1-norm of F over the batch
    for h in np.unique(lengths):
        # e^{−Fᵀh} grows like e^{‖F‖h}: exponentiate over h / 2^k with ‖F‖ h / 2^k <= 1, then
        # double k times, W₀(2s) = W₀(s) + Φᵀ W₀(s) Φ, W₁(2s) = W₁(s) + Φᵀ (W₁(s) + s W₀(s)) Φ
        k = max(0, int(np.ceil(np.log2(max(norm * h, 1.0)))))
        s = h / 2.0**k
        E = expm(M * s)
        phi = E[:, 2 * N :, 2 * N :]
        W0 = phi.transpose(0, 2, 1) @ E[:, N : 2 * N, 2 * N :]
        W1 = s * W0 - phi.transpose(0, 2, 1) @ E[:, :N, 2 * N :]
        for _ in range(k):
            pt = phi.transpose(0, 2, 1)
            W0, W1 = W0 + pt @ W0 @ phi, W1 + pt @ (W1 + s * W0) @ phi
            phi = phi @ phi
            s *= 2.0
        blocks[h] = (phi[:, :n, :], W0, W1)
    for t0, h, wj in zip(starts, lengths, w, strict=True):
        xi = np.concatenate([x, np.broadcast_to(wj, (G, m))], axis=1)
        step, W0, W1 = blocks[h]
        i0 = np.einsum("gi,gij,gj->g", xi, W0, xi)
        ise += i0
        itse += t0 * i0 + np.einsum("gi,gij,gj->g", xi, W1, xi)
        x = np.einsum("gij,gj->gi", step, xi)
    return ise, itse


def _lanes(lam: Array) -> tuple[NDArray[np.intp], NDArray[np.intp], int, int]:
    """An order of the G·n modes of ``lam`` (G, n) in which conjugate partners form two blocks.

    Returns ``order`` (G·n,), indices into ``lam.ravel()``, its inverse ``back`` (mode k is
    in lane ``back[k]``) and ``p``, ``q``: the first ``p`` lanes are the modes with ``Im λ >
    0``, the next ``q`` the real ones and the last ``p`` the partners of the first ``p`` in
    the same order. A is real, so a partner's modal quantities are the conjugates of its
    mate's: `_modal_criteria` propagates the first ``p + q`` lanes only. LAPACK returns a
    conjugate pair as neighbours, ``Im λ > 0`` first, and numpy's ``eig`` makes them exact
    conjugates; a batch that does not show that pattern gets the natural order with ``p =
    0`` and ``q = G·n`` (every mode propagated, complex or not).
    """
    flat = lam.ravel()
    n = lam.shape[1]
    up = np.flatnonzero(flat.imag > 0.0)
    real = np.flatnonzero(flat.imag == 0.0)
    down = up + 1
    if (
        2 * up.size + real.size == flat.size
        and np.all(up % n != n - 1)
        and np.array_equal(flat[down], flat[up].conj())
    ):
        order, p, q = np.concatenate([up, real, down]), up.size, real.size
    else:
        order, p, q = np.arange(flat.size), 0, flat.size
    back = np.empty_like(order)
    back[order] = np.arange(order.size)
    return order, back, p, q


def _phasors(theta: Array, scale: Array, work: Array, out: Array) -> None:
    """``out = scale · e^{iθ}`` elementwise, through ``t = tan(θ/2)``; overwrites both inputs.

    ``e^{iθ} = (1 − t² + 2it) / (1 + t²)``: one tangent instead of a sine and a cosine (or
    numpy's complex ``exp``, which calls both), several times faster where numpy's tangent is
    vectorised (x86-64 with AVX-512) and no slower elsewhere. The tangent is accurate to an
    ulp over any range (numpy's and the C library's alike) and ``θ/2`` is exact, which moves
    the angle by at most eps; ``(1 − t)(1 + t) / (1 + t²)`` (no cancellation) adds at most
    7 roundings of eps/2 and ``2t / (1 + t²)`` 4: each part of ``out`` is within
    ``5 eps |scale|`` of ``scale cos θ``, ``scale sin θ`` (absolute errors). ``t²`` cannot
    overflow: no double is closer than 2⁻⁶¹ to an odd multiple of π/2 (the worst case of
    argument reduction, J.-M. Muller, *Elementary Functions*, ch. 11), so ``|t| < 2⁶²``.
    In place on the inputs and ``work`` (2, ...), no new array (see `_Workspace`).
    """
    t = np.tan(np.multiply(theta, 0.5, out=theta), out=theta)
    den = np.multiply(t, t, out=work[0])
    den += 1.0
    k = np.divide(scale, den, out=den)  # scale / (1 + t²)
    c = np.subtract(1.0, t, out=work[1])
    c *= np.add(1.0, t, out=scale)
    np.multiply(c, k, out=out.real)
    t *= 2.0
    np.multiply(t, k, out=out.imag)


def _shifted(X: Array) -> Array:
    """The rows of ``X`` (J, p) moved up by one, ``X[j + 1]``, and a zero last row."""
    out = np.zeros_like(X)
    out[:-1] = X[1:]
    return out


def _modal_criteria(
    sub: Batch,
    basis: tuple[Array, Array, Array, Array],
    starts: Array,
    lengths: Array,
    w: Array,
    rcol: Array,
) -> tuple[Array, Array]:
    """ISE and ITSE of strictly stable candidates in their eigenbasis (the module doc).

    ``basis`` is ``(lam, V, W, d)`` from `tuning.modal.modal_basis` for the G candidates of ``sub``;
    ``w`` (J, m) are the batch's inputs per segment and ``rcol`` (m,) picks the set-point out
    of them (zeros in open loop).

    The sums over the segments are gathered in closed form. With the residues ``ρ = ĉ ∘ b̂ /
    λ`` (n, m) of ``c (sI − A)⁻¹ B`` over their poles and the input steps ``Δw_j = w_j −
    w_{j−1}`` (``w_{−1} = 0``), the modal outputs ``u = ĉ ∘ δ`` at the start of segment j are
    ``u_j = u'_{j−1} + ρ Δw_j`` and at its end ``u'_j = e^{Λ h_j} u_j`` (from rest, ``u'_{−1}
    = 0``), and ``ε_j = κ · w_j`` with ``κ = rcol + c A⁻¹ B − Dy`` (m,). Every sum over
    segments the criteria need is then a sum over j of the ends ``u'_j`` weighted by the
    inputs (weights the same for every candidate), or ``ρ`` times such a sum of the inputs
    alone:

    - the linear terms: ``Σ_j ε_j u'_j``, ``Σ_j ε_j u_j = Σ_j ε_{j+1} u'_j + ρ Σ_j Δw_j ε_j``
      and the same weighted by the start ``t_j`` or the end ``t_{j+1}`` of a segment;
    - the quadratic forms ``Σ_j (dᵀ P₀ d − d'ᵀ P₀ d') = −Σ_il M_il Γ_il`` (``M`` the Cauchy
      matrix of the module doc) through the Gram matrix ``Γ = Σ_j (ū_j u_jᵀ − ū'_j u'_jᵀ) =
      ρ̄ Ω ρᵀ + Z̄ ρᵀ + ρ̄ Zᵀ − ū'_{J−1} u'_{J−1}ᵀ``, telescoped by ``u_{j+1} = u'_j + ρ Δw_{j+1}``,
      with ``Ω = Σ_j Δw_j Δw_jᵀ`` and ``Z = Σ_j u'_j Δw_{j+1}ᵀ``; ``P₁`` likewise with ``M ∘ M``,
      and the weights ``t_j`` of the ITSE likewise.

    So the J segments cost one recurrence over the G·n modes (two operations a segment), the
    exponentials of the modes that are not the conjugates of others (`_lanes`) and one real
    matrix product of the ends (J, 2·G·n) with the inputs' weights (J, 6m); the rest is
    O(G n² m) whatever J. Input columns that stay zero are left out.
    """
    lam, V, W, d = basis
    G, n = lam.shape
    J = lengths.size
    cols = np.flatnonzero(np.abs(w).max(axis=0))
    m = cols.size
    if not m:  # no input ever: the loop stays at rest
        return np.zeros(G), np.zeros(G)
    wc = w[:, cols]
    dw = wc.copy()
    dw[1:] -= wc[:-1]  # Δw_j, (J, m)
    ends = starts + lengths
    # complex times real products as real products on the interleaved (Re, Im) views
    Vf = np.ascontiguousarray(V).view(float)
    ch = ((sub.Cy * d)[:, None, :] @ Vf).view(complex)[:, 0]  # ĉ = c D V, (G, n)
    Bd = sub.B[:, :, cols] / d[:, :, None]
    Wt = W.transpose(0, 2, 1)  # contiguous as `tuning.modal.modal_basis` makes it
    bh = (Bd.transpose(0, 2, 1) @ np.ascontiguousarray(Wt).view(float)).view(complex)
    il = 1.0 / lam
    rho = (bh * (ch * il)[:, None, :]).transpose(1, 0, 2).copy()  # ρ, (m, G, n)
    kap = (rcol[cols, None] + np.einsum("agi->ag", rho).real - sub.Dy[:, cols].T).T  # (G, m)
    # the recurrence over segments, in lanes (`_lanes`): the G·n modes in one row
    order, back, p, q = _lanes(lam)
    lanes = order[: p + q]  # the modes propagated; the other p are their conjugates
    ll = lam.ravel()[lanes]
    X = _WORK.get("X", (J, p + q), complex)  # ρ Δw_j, then u'_j
    np.matmul(dw, rho.reshape(m, G * n).take(lanes, axis=1).view(float), out=X.view(float))
    a = _WORK.get("a", (J, p + q), complex)  # e^{λ h_j}
    h = lengths[:, None]
    f = _WORK.get("f", (4, J, p))
    np.exp(np.multiply(h, ll[None, :p].real, out=f[1]), out=f[1])
    _phasors(np.multiply(h, ll[None, :p].imag, out=f[0]), f[1], f[2:], a[:, :p])
    if np.any(ll[p:].imag):  # not LAPACK's pattern (`_lanes`): every mode by itself
        np.exp(h * ll[None, p:], out=a[:, p:])
    else:  # the real modes
        g = _WORK.get("g", (J, q))
        np.exp(np.multiply(h, ll[None, p:].real, out=g), out=a[:, p:].real)
        a[:, p:].imag = 0.0
    X[0] *= a[0]
    for j in range(1, J):
        X[j] += X[j - 1]
        X[j] *= a[j]  # u'_j, the end of segment j
    # Σ_j (weight_j) u'_j for the weights below, one real product (J, 2(p + q)) x (J, 6m)
    nxt, dnxt = _shifted(wc), _shifted(dw)
    weights = np.concatenate(
        [wc, nxt, ends[:, None] * wc, ends[:, None] * nxt, dnxt, ends[:, None] * dnxt], axis=1
    )
    sums = _WORK.get("sums", (6 * m + 1, G * n), complex)
    np.matmul(weights.T, X.view(float), out=sums[:-1, : p + q].view(float))
    sums[-1, : p + q] = X[J - 1]  # u' at the horizon
    np.conjugate(sums[:, :p], out=sums[:, p + q :])  # the partners (real weights)
    sums = sums.take(back, axis=1, out=_WORK.get("natural", (6 * m + 1, G * n), complex))
    sums = sums.reshape(6 * m + 1, G, n)  # back to (G, n)
    # linear terms: Σ_j ε_j (u'_j − u_j) and Σ_j ε_j (t_{j+1} u'_j − t_j u_j), per mode
    kt = kap.T[:, :, None]  # (m, G, 1)
    steps = np.stack([dw.T @ wc, dw.T @ (starts[:, None] * wc)])  # Σ_j Δw_j (1, t_j) w_jᵀ
    beta = np.einsum("kab,gb->kag", steps, kap)[:, :, :, None]  # (2, m, G, 1)
    lin = (sums[: 4 * m].reshape(2, 2, m, G, n) * kt).sum(axis=2)  # [ε, tε] x [end, next]
    lin = lin[:, 0] - lin[:, 1] - (rho * beta).sum(axis=1)  # (2, G, n)
    # quadratic forms: Re Σ_ib L_ib (M R)_ib with R = [ρ, u'] and, for Γ and its t-weighted
    # kin, L = [ρ̄ Ω + 2 Z̄, −ū'] and [ρ̄ Ω_t + 2 Z̄_t, −T ū'] (Z̄ρᵀ + ρ̄Zᵀ: twice the real part)
    omega = np.stack([dw.T @ dw, dw.T @ (starts[:, None] * dw)])  # (2, m, m)
    rc = rho.conj().reshape(m, G * n)
    Lq = np.empty((2, m + 1, G, n), complex)
    Lq[:, :m] = (omega @ rc).reshape(2, m, G, n) + 2.0 * sums[4 * m : 6 * m].conj().reshape(
        2, m, G, n
    )
    Lq[0, m] = -sums[-1].conj()
    Lq[1, m] = -ends[-1] * sums[-1].conj()
    R = np.empty((G, n, m + 1), complex)
    R[:, :, :m] = rho.transpose(1, 2, 0)
    R[:, :, m] = sums[-1]
    MM = _WORK.get("M", (G, 2 * n, n), complex)  # M, then M ∘ M
    M = np.add(lam.conj()[:, :, None], lam[:, None, :], out=MM[:, :n])
    np.divide(1.0, M, out=M)
    np.multiply(M, M, out=MM[:, n:])
    MR = np.matmul(MM, R, out=_WORK.get("MR", (G, 2 * n, m + 1), complex))  # M R, (M ∘ M) R
    MR = MR.reshape(G, 2, n, m + 1).transpose(1, 3, 0, 2)  # (2, m + 1, G, n)
    q0 = np.einsum("bgi,bgi->g", Lq[0], MR[0]).real  # Re Σ M∘Γ
    q2 = np.einsum("bgi,bgi->g", Lq[0], MR[1]).real  # Re Σ (M∘M)∘Γ
    q1 = np.einsum("bgi,bgi->g", Lq[1], MR[0]).real  # Re Σ M∘Γ_t
    eps = kap @ wc.T  # (G, J)
    e2 = eps * eps
    ise = e2 @ lengths - 2.0 * np.einsum("gi,gi->g", lin[0], il).real - q0
    itse = e2 @ (starts * lengths + 0.5 * lengths * lengths) + q2 - q1
    itse -= 2.0 * np.einsum("gi,gi->g", lin[1] - lin[0] * il, il).real
    return ise, itse


def _other_paths(
    batch: Batch,
    rest: NDArray[np.intp],
    segments: tuple[Array, Array, Array, Array, Array],
    ise: Array,
    itse: Array,
) -> None:
    """ISE and ITSE, into ``ise`` and ``itse``, of the candidates ``rest`` off the modal path.

    +inf if unstable (`tuning.simulation.unstable`), the equilibrium and Lyapunov form if
    strictly stable, Van Loan's block exponential if a mode is on the imaginary axis.
    ``segments`` is ``(starts, lengths, w, r, rcol)`` as `quadratic_criteria` has them.
    """
    starts, lengths, w, r, rcol = segments
    with np.errstate(all="ignore"):
        A = batch.A[rest]
        bad = unstable(A)
        decays = _decaying(A)
    for idx, method in (
        (rest[decays], "lyapunov"),
        (rest[~bad & ~decays], "van-loan"),
    ):
        if not idx.size:
            continue
        with np.errstate(all="ignore"):
            d = _balance(batch.A[idx])  # x = D x̃: the same criteria, better conditioned
            sub = Batch(
                batch.A[idx] * d[:, None, :] / d[:, :, None],
                batch.B[idx] / d[:, :, None],
                batch.Cy[idx] * d,
                batch.Dy[idx],
                batch.Cu[idx] * d,
                batch.Du[idx],
            )
            if method == "lyapunov":
                i0, i1 = _lyapunov_criteria(sub, starts, lengths, w, r)
            else:
                i0, i1 = _van_loan_criteria(sub, starts, lengths, w, rcol)
        ise[idx], itse[idx] = i0, i1


def quadratic_criteria(batch: Batch, scenario: Scenario, *, modal: bool = True) -> dict[str, Array]:
    """Exact ISE and ITSE of ``e = r − y`` for a linear batch driven through a scenario.

    Continuous time, from rest at t = 0 to the horizon T: ``ISE = ∫₀ᵀ e² dt`` and ``ITSE =
    ∫₀ᵀ t e² dt``, from the switching instants of the set-point (the force in open loop),
    road and load, not from samples: the result does not depend on the scenario's step dt.
    (The kernel samples the signals at the steps, so a switching instant that is not a
    multiple of dt moves to the next step there.) See the module doc for the closed form.

    Which way a candidate goes: one batched eigendecomposition ``A = V Λ V⁻¹`` of all of them
    decides (`tuning.modal.modal_basis`). A candidate whose eigenvectors ``V`` in balanced
    coordinates (`tuning.modal.scales`; columns of unit 2-norm) have ``n · eps · κ₁(V) <=
    MODAL_RTOL`` (``κ₁(V) <= 6.4e3`` for n = 7) and whose eigenvalues are strictly stable beyond
    their rounding takes the modal path: its rounding there grows like ``n · eps · κ(V)``, held
    below `MODAL_RTOL` (1e-11), the tightest tolerance the tests put on an exact criterion. One
    unstable beyond the rounding of its eigenvalues is +inf at once. Every other candidate goes
    as it did before the modal path existed: +inf if `tuning.simulation.unstable`, the
    equilibrium and Lyapunov form (one ``expm`` per distinct segment length) if strictly stable,
    Van Loan's block exponential if it has a mode on the imaginary axis.

    Parameters
    ----------
    batch : Batch
        S continuous-time systems: a closed loop (`tuning.loop.Loop.closed`, inputs
        `INPUTS`, or only the scenario's: r, road[, load]) for a closed-loop scenario, the
        plant alone (`tuning.loop.Loop.open`) for an open-loop one (then ``r = 0``).
    scenario : Scenario
        Without measurement noise.
    modal : bool, optional
        False: no candidate takes the modal path (the reference it is tested against).

    Returns
    -------
    dict
        ``"ise"`` (S,), units of y² · s, and ``"itse"`` (S,), units of y² · s²; +inf for an
        unstable candidate (`tuning.simulation.unstable`), never NaN.

    Raises
    ------
    ConfigError
        If the scenario has measurement noise (white noise is not piecewise constant with a
        few switching instants: use `stationary_covariance` for its variance, or simulate), or
        the batch's inputs do not fit the scenario.
    """
    if scenario.has_noise:
        raise ConfigError(
            f"scenario {scenario.name!r} has measurement noise, which is not piecewise "
            "constant: quadratic_criteria needs noise-free scenarios (simulate it instead)"
        )
    columns = _columns(batch, scenario)
    starts, lengths, w_all = _segments(scenario)
    w = np.ascontiguousarray(w_all[:, columns])
    rcol = np.zeros(len(columns))
    if not scenario.open_loop:
        rcol[0] = 1.0  # column 0 is the set-point
    r = w @ rcol
    S = batch.size
    ise = np.full(S, np.inf)
    itse = np.full(S, np.inf)
    rest = np.arange(S)
    if modal:
        with np.errstate(all="ignore"):
            take, lam, V, W, d, _, growing = modal_basis(batch.A, MODAL_RTOL)
            if take.size:
                sub = batch if take.size == S else batch.select_rows(take)
                ise[take], itse[take] = _modal_criteria(
                    sub, (lam, V, W, d), starts, lengths, w, rcol
                )
        left = np.ones(S, dtype=bool)
        left[take] = left[growing] = False  # growing: +inf
        rest = np.flatnonzero(left)
    if rest.size:
        _other_paths(batch, rest, (starts, lengths, w, r, rcol), ise, itse)
    for v in (ise, itse):
        v[~np.isfinite(v)] = np.inf
    return {"ise": ise, "itse": itse}
