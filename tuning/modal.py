"""The real modal form of a batch of linear systems, for the modal variant of the kernel.

A stable loop with distinct eigenvalues is stepped exactly as well in its modal coordinates
``z`` (``x = T z``) as in its states: ``z_{k+1} = Φ_J z_k + Γ_J w_k`` with Φ_J block
diagonal, 2 × 2 blocks for complex pairs (and for pairs of real eigenvalues, diagonal) and a
1 × 1 block when n is odd. The kernel then reads 4·(n // 2) + n % 2 entries of Φ per step
instead of n² (13 against 49 for the paper's 7-state loop): 1.6× as fast (`tuning._step`,
``_advance_modal``).

How exact it is depends on the conditioning of T. The loop is first balanced by a diagonal
similarity of powers of 2 (exact in floating point: as LAPACK's ``gebal`` scales, without
permuting), which takes κ(T) of the paper's loops from 10³–10⁶ to 5–60 (median and largest
over 1,371 random stable PIDs). A system whose κ₁(T) exceeds `KAPPA_MAX`, or with a repeated
(or nearly repeated) eigenvalue, is left to the dense form (`tuning.simulation.discretise`).

For a complex pair ``λ = σ + iω`` with eigenvector ``v`` the real coordinates are those of
``Re v`` and ``Im v``, and over one step ``dt`` (μ = e^{λ dt}, g = (e^{λ dt} − 1)/λ)::

    Φ_J = [[Re μ, Im μ], [−Im μ, Re μ]]      Γ_J = [[Re g, Im g], [−Im g, Re g]] T⁻¹ B

with g from ``expm1`` so that it keeps its digits when |λ dt| is small.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from tuning.loop import Batch

Array = NDArray[np.float64]

#: largest κ₁(T) = ‖T‖₁ ‖T⁻¹‖₁ of the (balanced) modal transformation used; above it, the
#: dense form. A rounding error in the modal coordinates reaches y amplified by at most κ₁(T),
#: and a slow mode carries it over up to 1/(1 − ρ) steps (ρ the spectral radius of Φ); the
#: dense form has its own rounding of the same kind (tests/test_modal.py states the bound).
#: Relative to an output much smaller than ``|C| |x|`` (a force of 1e-99 N from Kc = 1e-100)
#: the modal form's rounding can be large where the dense form's is not.
KAPPA_MAX = 1e3

#: sweeps of the balancing at most: on 713 stable random PIDs of the paper's loop, κ₁(T) had
#: median 13 and largest 212 after one sweep, 6.3 and 85 after three, where it converged
MAX_SWEEPS = 4


def balance(A: Array) -> tuple[Array, Array]:
    """Diagonal balancing of a batch: ``Ab = D⁻¹ A D`` with D a diagonal of powers of 2.

    Each state in turn is scaled by the power of 2 nearest to ``sqrt(r / c)`` (the 2-norms of
    its row and column off the diagonal) when that reduces ``r + c`` by 5 %, as LAPACK's
    ``gebal`` does, until a sweep changes nothing.

    Parameters
    ----------
    A : (S, n, n) ndarray

    Returns
    -------
    Ab : (S, n, n) ndarray
    d : (S, n) ndarray
        The diagonal of D.
    """
    Ab = np.array(A, dtype=float)
    S, n, _ = Ab.shape
    d = np.ones((S, n))
    off = ~np.eye(n, dtype=bool)
    for _ in range(MAX_SWEEPS):
        changed = False
        for i in range(n):
            c = np.sqrt(np.sum(np.where(off[:, i], Ab[:, :, i], 0.0) ** 2, axis=1))
            r = np.sqrt(np.sum(np.where(off[i], Ab[:, i, :], 0.0) ** 2, axis=1))
            ok = (c > 0) & (r > 0) & np.isfinite(c) & np.isfinite(r)
            with np.errstate(divide="ignore", invalid="ignore"):
                f = np.where(ok, np.exp2(np.round(0.5 * np.log2(np.where(ok, r / c, 1.0)))), 1.0)
            f = np.where((c * f + r / f) < 0.95 * (c + r), f, 1.0)
            if np.any(f != 1.0):
                changed = True
                Ab[:, :, i] *= f[:, None]
                Ab[:, i, :] /= f[:, None]
                d[:, i] *= f
        if not changed:
            break
    return Ab, d


def _phi1(z: NDArray[np.complex128]) -> NDArray[np.complex128]:
    """``(e^z − 1) / z`` (1 at z = 0), with ``expm1`` for the real part's digits at small |z|."""
    x, y = z.real, z.imag
    em1 = np.expm1(x) * np.cos(y) - 2.0 * np.sin(0.5 * y) ** 2 + 1j * np.exp(x) * np.sin(y)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(z == 0, 1.0 + 0j, em1 / np.where(z == 0, 1.0, z))


class ModalForm(NamedTuple):
    """The modal forms of a batch (see `modal_form`)."""

    #: (S,) which systems have one (κ₁(T) <= `KAPPA_MAX`, everything finite)
    ok: NDArray[np.bool_]
    #: (NC, 1, G) the entries of Φ_J of the G ``ok`` systems, candidates last (each 2 × 2
    #: block row by row, then the 1 × 1 block)
    phi: Array
    #: (n, m, G) Γ_J
    gam: Array
    #: (n, G) the output rows ``Cy T`` and ``Cu T`` (the feedthroughs are the batch's own)
    cy: Array
    cu: Array
    #: (S,) κ₁(T) of every system (inf where it has no eigendecomposition)
    kappa: Array


def modal_form(batch: Batch, dt: float) -> ModalForm:
    """The discrete modal form of the systems of a batch that have a well-conditioned one.

    Parameters
    ----------
    batch : Batch
        Stable systems (S of them).
    dt : float
        Step, s.

    Returns
    -------
    ModalForm
    """
    A = batch.A
    S, n, _ = A.shape
    m = batch.B.shape[2]
    nb = n // 2
    ok = np.zeros(S, dtype=bool)
    kap = np.full(S, np.inf)
    empty = (np.zeros((4 * nb + n % 2, 1, 0)), np.zeros((n, m, 0)), np.zeros((n, 0)))
    empty += (np.zeros((n, 0)),)
    finite = np.flatnonzero(np.all(np.isfinite(A), axis=(1, 2)))
    if finite.size == 0:
        return ModalForm(ok, *empty, kap)
    Ab, d = balance(A[finite])
    lam, V = np.linalg.eig(Ab)
    G = finite.size
    T = np.zeros((G, n, n))
    mu_blocks = np.zeros((G, n, n))  # Φ_J
    g_blocks = np.zeros((G, n, n))  # the integral of e^{J τ} over the step
    mu = np.exp(lam * dt)
    g = dt * _phi1(lam * dt)
    pairs = np.sum(lam.imag > 0, axis=1)
    for p in np.unique(pairs):
        sel = np.flatnonzero(pairs == p)
        im = lam[sel].imag
        first = np.argsort(~(im > 0), axis=1, kind="stable")[:, :p]  # the λ with Im λ > 0
        reals = np.argsort(~(im == 0), axis=1, kind="stable")[:, : n - 2 * p]
        rows = sel[:, None]
        for b in range(p):  # the complex pairs in slots 2b, 2b + 1
            j = first[:, b : b + 1]
            v = np.take_along_axis(V[sel], j[:, None, :], axis=2)[:, :, 0]
            T[sel, :, 2 * b] = v.real
            T[sel, :, 2 * b + 1] = v.imag
            for grid, val in ((mu_blocks, mu), (g_blocks, g)):
                z = np.take_along_axis(val[sel], j, axis=1)[:, 0]
                grid[sel, 2 * b, 2 * b] = z.real
                grid[sel, 2 * b, 2 * b + 1] = z.imag
                grid[sel, 2 * b + 1, 2 * b] = -z.imag
                grid[sel, 2 * b + 1, 2 * b + 1] = z.real
        for k in range(n - 2 * p):  # the real ones in the slots after them
            slot = 2 * p + k
            j = reals[:, k : k + 1]
            T[sel, :, slot] = np.take_along_axis(V[sel], j[:, None, :], axis=2)[:, :, 0].real
            mu_blocks[rows[:, 0], slot, slot] = np.take_along_axis(mu[sel], j, axis=1)[:, 0].real
            g_blocks[rows[:, 0], slot, slot] = np.take_along_axis(g[sel], j, axis=1)[:, 0].real
    with np.errstate(all="ignore"):
        try:
            Tinv = np.linalg.inv(T)
        except np.linalg.LinAlgError:  # some T singular: one at a time
            Tinv = np.full_like(T, np.nan)
            for s in range(G):
                try:
                    Tinv[s] = np.linalg.inv(T[s])
                except np.linalg.LinAlgError:
                    pass
        kappa = np.abs(T).sum(axis=1).max(axis=1) * np.abs(Tinv).sum(axis=1).max(axis=1)
        Bz = Tinv @ (batch.B[finite] / d[:, :, None])  # T⁻¹ D⁻¹ B
        gam = g_blocks @ Bz
        cy = np.einsum("sn,snk->sk", batch.Cy[finite] * d, T)  # Cy D T
        cu = np.einsum("sn,snk->sk", batch.Cu[finite] * d, T)
    good = (
        (kappa <= KAPPA_MAX)
        & np.all(np.isfinite(gam), axis=(1, 2))
        & np.all(np.isfinite(cy), axis=1)
        & np.all(np.isfinite(cu), axis=1)
        & np.all(np.isfinite(mu_blocks), axis=(1, 2))
    )
    ok[finite[good]] = True
    kap[finite] = np.where(np.isfinite(kappa), kappa, np.inf)
    if not np.any(good):
        return ModalForm(ok, *empty, kap)
    idx = [(2 * b + r, 2 * b + c) for b in range(nb) for r in (0, 1) for c in (0, 1)]
    idx += [(n - 1, n - 1)] * (n % 2)
    rr, cc = np.array(idx, dtype=int).reshape(-1, 2).T
    phi = mu_blocks[good][:, rr, cc]  # (G', NC)
    return ModalForm(
        ok,
        np.ascontiguousarray(phi.T[:, None, :]),
        np.ascontiguousarray(gam[good].transpose(1, 2, 0)),
        np.ascontiguousarray(cy[good].T),
        np.ascontiguousarray(cu[good].T),
        kap,
    )
