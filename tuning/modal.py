"""The balanced modal basis of a batch of linear systems, and the modal form the kernel steps.

`modal_basis` is one batched eigendecomposition ``A = D V Λ V⁻¹ D⁻¹`` of a batch in
coordinates balanced by powers of 2 (`scales`), and the test of which candidates it serves
accurately: the exact ISE/ITSE of `tuning.covariance` and the linear kernel both use it.

`modal_form` turns it into what the kernel's modal variant steps (`tuning._step`,
``_advance_modal``): a stable loop in its real modal coordinates, ``z_{k+1} = Φ_J z_k + Γ_J
w_k`` with Φ_J block diagonal, 2 × 2 blocks for complex pairs (and, diagonal, for pairs of
real eigenvalues) and a 1 × 1 block when n is odd. The kernel then reads 4·(n // 2) + n % 2
entries of Φ per step instead of n² (13 against 49 for the paper's 7-state loop): 1.6× as
fast (``benchmarks/kernel_speed.py``). A loop whose eigenvectors are worse conditioned than
`KAPPA_MAX`, or not clearly decaying, keeps the dense form (`tuning.simulation.discretise`).

For a complex pair ``λ = σ + iω`` with left and right eigenvectors ``w``, ``v`` (rows of V⁻¹,
columns of V) the real coordinates are ``p + i q = w D⁻¹ x``, and over one step ``dt``
(μ = e^{λ dt}, g = (e^{λ dt} − 1)/λ)::

    [p, q]' = [[Re μ, −Im μ], [Im μ, Re μ]] [p, q] + [Re, Im](g w D⁻¹ B) w_k
    y = 2 Re(Cy D v) p − 2 Im(Cy D v) q + ...

with g from ``expm1`` so that it keeps its digits when |λ dt| is small.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from tuning.loop import Batch

Array = NDArray[np.float64]

#: a mode counts as decaying when its real part is below ``−DECAY · max(1, max|λ|)``; the same
#: relative threshold `tuning.simulation.unstable` uses for "not growing"
DECAY = 1e-9

#: largest κ₁(V) (balanced coordinates, unit columns) of a loop the kernel steps in its modal
#: form; above it, the dense form. A rounding error in the modal coordinates reaches y
#: amplified by at most κ₁(V), and a slow mode carries it over up to 1/(1 − ρ) steps (ρ the
#: spectral radius of Φ); the dense form has its own rounding of the same kind
#: (tests/test_modal.py states the bound). Relative to an output much smaller than ``|C| |x|``
#: (a force of 1e-99 N from Kc = 1e-100) the modal form's rounding can be large where the
#: dense form's is not.
KAPPA_MAX = 1e3


def scales(A: Array, sweeps: int = 30, start: Array | None = None) -> Array:
    """Diagonal scalings ``d`` (S, n), powers of 2, that roughly balance the finite ``A``.

    The balancing of `tuning.covariance._balance` (``D⁻¹ A D`` with rows and columns of
    comparable norms, so that the eigenvectors are as well conditioned as a diagonal scaling
    makes them) by simultaneous rather than sequential updates: each sweep scales every state
    ``i`` at once by the power of 2 nearest to ``(rᵢ / cᵢ)^{1/4}`` (half of Osborne's step ``(rᵢ
    / cᵢ)^{1/2}``, which keeps the simultaneous updates from overshooting), with ``rᵢ``, ``cᵢ``
    the 1-norms of row and column ``i`` off the diagonal, until no state moves. A few numpy
    operations a sweep on (S, n, n) arrays instead of as many per state: on the paper's loop 6
    sweeps, 2.3x faster than `tuning.covariance._balance`, ``κ₁`` of the eigenvectors within
    1.3x of its. ``start`` (S, n) or (1, n), powers of 2: the scalings to start from
    (`modal_basis` starts from those of the batch's mean ``|A|``, which saves half the sweeps
    when the candidates share a structure).

    The candidates are kept on the last axis, so that the row and column sums add n slices
    of (n, S) instead of reducing S·n short rows, and a candidate none of whose states moves
    in a sweep leaves the iteration (it would not move again: its ``|D⁻¹ A D|`` is fixed):
    on the paper's loop, starting from the mean's scalings, 256, 155, 57 and 9 candidates in
    the four sweeps.
    """
    S, n, _ = A.shape
    d = np.ones((S, n)) if start is None else np.broadcast_to(start, (S, n)).copy()
    dt = d.T
    M = np.ascontiguousarray(np.abs(A).transpose(1, 2, 0))  # (i, j, S)
    M *= dt[None, :, :] / dt[:, None, :]  # |D⁻¹ A D|
    M[np.arange(n), np.arange(n)] = 0.0
    active = np.arange(S)
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(sweeps):
            step = np.round(0.25 * np.log2(M.sum(axis=1) / M.sum(axis=0)))  # (n, active)
            step[~np.isfinite(step)] = 0.0
            moves = np.any(step != 0.0, axis=0)
            if not moves.all():
                if not moves.any():
                    break
                keep = np.flatnonzero(moves)
                active, M, step = active[keep], M.take(keep, axis=2), step[:, keep]
            f = np.exp2(step)
            M *= f[None, :, :] / f[:, None, :]  # exactly: powers of 2
            d[active] *= f.T
    return d


def modal_basis(
    A: Array, rtol: float, shared_start: bool = True
) -> tuple[Array, Array, Array, Array, Array, Array, Array]:
    """A batch's balanced eigendecomposition, and which candidates may use it.

    The basis of the modal path of `tuning.covariance.quadratic_criteria` and of the modal
    form the linear kernel steps (`modal_form`).

    Parameters
    ----------
    A : (S, n, n) ndarray
        State matrices, 1/s.
    rtol : float
        Largest ``n · eps · κ₁(V)`` accepted: the relative rounding the use may add.
    shared_start : bool
        Start the balancing of every candidate from that of the batch's mean ``|A|`` (fewer
        sweeps), which makes a candidate's rounding depend on the batch it is in; False:
        each from no scaling, so that its numbers are its own (what the kernel needs, whose
        chunks differ with ``--jobs``).

    Returns
    -------
    take : (K,) ndarray of int
        The candidates that take the modal path: finite ``A`` whose eigenvectors ``V`` of the
        balanced ``Ã = D⁻¹ A D`` (`scales`; columns of unit 2-norm) have ``n · eps · κ₁(V)
        <= rtol`` and whose eigenvalues are all clearly decaying, ``Re λ + ρ < −DECAY ·
        max(1, max|λ|)``, with ``ρ = n · eps · κ₁(V) ‖Ã‖₁`` the eigenvalues' rounding
        (Bauer–Fike: a backward error of ``n · eps ‖Ã‖`` moves them by at most ``κ(V)`` times
        that), so that no rounding puts a candidate `_decaying` rejects on the modal path.
    lam : (K, n) complex ndarray
        Their eigenvalues, 1/s, in LAPACK's order (a conjugate pair as neighbours,
        ``Im λ > 0`` first).
    V, W : (K, n, n) complex ndarrays
        ``V`` and ``V⁻¹`` (the modal coordinates are ``V⁻¹ D⁻¹ x``).
    d : (K, n) ndarray
        The diagonal of ``D``.
    kappa : (K,) ndarray
        ``κ₁(V) = ‖V‖₁ ‖V⁻¹‖₁``.
    growing : ndarray of int
        The candidates that are clearly unstable, ``max Re λ − ρ > DECAY · max(1, max|λ|)``
        (the threshold of `tuning.simulation.unstable`, beyond the rounding).

    Notes
    -----
    ``κ(V)`` is taken in the balanced coordinates, the ones LAPACK computes the eigenvectors
    in: a scaling chosen from ``V`` itself (its rows to unit norm, say) could make a nearly
    defective ``A``'s eigenvectors look well conditioned while the modal sums still cancel.
    """
    S, n, _ = A.shape
    with np.errstate(over="ignore", invalid="ignore"):  # a sum is finite iff its terms are,
        idx = np.flatnonzero(np.isfinite(np.einsum("kij->k", A)))  # or it overflowed (left out)
    if not n:  # no states: nothing for the modal path to do
        idx = idx[:0]
    Ai = A if idx.size == S else A[idx]
    start = scales(np.abs(Ai).mean(axis=0, keepdims=True)) if shared_start else None
    d = scales(Ai, start=start)
    Ab = Ai * (d[:, None, :] / d[:, :, None])
    try:
        lam, V = np.linalg.eig(Ab)
    except np.linalg.LinAlgError:  # QR iteration did not converge for some candidate
        idx, d, Ab = idx[:0], d[:0], Ab[:0]
        lam, V = np.zeros((0, n)), np.zeros((0, n, n))
    lam = np.asarray(lam, dtype=complex)  # eig gives real arrays for an all-real spectrum
    V = np.asarray(V, dtype=complex)
    if not idx.size:
        return idx, lam, V, V, d, np.zeros(0), idx
    Vt = V.transpose(0, 2, 1)
    try:  # V⁻¹ as the transpose of (Vᵀ)⁻¹, rows contiguous (`tuning.covariance._modal_criteria`)
        W = np.linalg.inv(Vt).transpose(0, 2, 1)
    except np.linalg.LinAlgError:  # an exactly singular V (a defective A): one at a time
        W = np.full_like(V, np.inf)
        for k in range(V.shape[0]):
            try:
                W[k] = np.linalg.inv(V[k])
            except np.linalg.LinAlgError:
                pass
    # 1-norms, the largest column sums (einsum: faster than sum over a short axis)
    kappa = np.einsum("kij->kj", np.abs(V)).max(axis=1)
    kappa *= np.einsum("kij->kj", np.abs(W)).max(axis=1)
    with np.errstate(invalid="ignore"):  # a NaN in λ or V fails every test below
        rel = n * np.finfo(float).eps * kappa  # inf for a singular V
        rho = rel * np.einsum("kij->kj", np.abs(Ab)).max(axis=1)
        scale = np.maximum(1.0, np.abs(lam).max(axis=1))
        top = lam.real.max(axis=1)
        ok = (rel <= rtol) & (top + rho < -DECAY * scale)
        growing = idx[top - rho > DECAY * scale]
    if ok.all():
        return idx, lam, V, W, d, kappa, growing
    return idx[ok], lam[ok], V[ok], W[ok], d[ok], kappa[ok], growing


def _phi1(z: NDArray[np.complex128]) -> NDArray[np.complex128]:
    """``(e^z − 1) / z`` (1 at z = 0), with ``expm1`` for the real part's digits at small |z|."""
    x, y = z.real, z.imag
    em1 = np.expm1(x) * np.cos(y) - 2.0 * np.sin(0.5 * y) ** 2 + 1j * np.exp(x) * np.sin(y)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(z == 0, 1.0 + 0j, em1 / np.where(z == 0, 1.0, z))


class ModalForm(NamedTuple):
    """The modal forms of a batch (see `modal_form`)."""

    #: (S,) which systems have one (`modal_basis` with κ₁(V) <= `KAPPA_MAX`, all finite)
    ok: NDArray[np.bool_]
    #: (NC, 1, G) the entries of Φ_J of the G ``ok`` systems, candidates last (each 2 × 2
    #: block row by row, then the 1 × 1 block)
    phi: Array
    #: (n, m, G) Γ_J
    gam: Array
    #: (n, G) the output rows of ``y`` and ``u`` in the modal coordinates (the feedthroughs
    #: are the batch's own)
    cy: Array
    cu: Array
    #: (S,) κ₁(V) of the ``ok`` systems (inf for the others)
    kappa: Array


def modal_form(batch: Batch, dt: float) -> ModalForm:
    """The discrete real modal form of the systems of a batch that have a well-conditioned one.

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
    nb, nc = n // 2, 4 * (n // 2) + n % 2
    ok = np.zeros(S, dtype=bool)
    kap = np.full(S, np.inf)
    with np.errstate(all="ignore"):
        rtol = n * np.finfo(float).eps * KAPPA_MAX
        take, lam, V, W, d, kappa, _ = modal_basis(A, rtol, shared_start=False)
        mu = np.exp(lam * dt)
        gam_c = (dt * _phi1(lam * dt))[:, :, None] * (W @ (batch.B[take] / d[:, :, None]))
        cvy = np.einsum("gn,gnk->gk", batch.Cy[take] * d, V)  # Cy D V
        cvu = np.einsum("gn,gnk->gk", batch.Cu[take] * d, V)
    G = take.size
    phi = np.zeros((G, nc))
    gam = np.zeros((G, n, m))
    cy = np.zeros((G, n))
    cu = np.zeros((G, n))
    pairs = np.sum(lam.imag > 0, axis=1)
    for p in np.unique(pairs):
        sel = np.flatnonzero(pairs == p)
        im = lam[sel].imag
        up = np.argsort(~(im > 0), axis=1, kind="stable")[:, :p]  # the λ with Im λ > 0
        real = np.argsort(~(im == 0), axis=1, kind="stable")[:, : n - 2 * p]
        for slot, j, pair in [(2 * b, up[:, b : b + 1], True) for b in range(p)] + [
            (2 * p + k, real[:, k : k + 1], False) for k in range(n - 2 * p)
        ]:
            z = np.take_along_axis(mu[sel], j, axis=1)[:, 0]
            g = np.take_along_axis(gam_c[sel], j[:, :, None], axis=1)[:, 0]
            vy = np.take_along_axis(cvy[sel], j, axis=1)[:, 0]
            vu = np.take_along_axis(cvu[sel], j, axis=1)[:, 0]
            if pair:  # slots slot, slot + 1: the block [[Re μ, −Im μ], [Im μ, Re μ]]
                b = slot // 2
                phi[sel, 4 * b : 4 * b + 4] = np.stack([z.real, -z.imag, z.imag, z.real], 1)
                gam[sel, slot], gam[sel, slot + 1] = g.real, g.imag
                cy[sel, slot], cy[sel, slot + 1] = 2 * vy.real, -2 * vy.imag
                cu[sel, slot], cu[sel, slot + 1] = 2 * vu.real, -2 * vu.imag
            else:  # a diagonal entry of a block, or the 1 × 1 block
                at = 4 * (slot // 2) + 3 * (slot % 2) if slot < 2 * nb else nc - 1
                phi[sel, at] = z.real
                gam[sel, slot] = g.real
                cy[sel, slot], cu[sel, slot] = vy.real, vu.real
    good = (
        np.all(np.isfinite(phi), axis=1)
        & np.all(np.isfinite(gam), axis=(1, 2))
        & np.all(np.isfinite(cy), axis=1)
        & np.all(np.isfinite(cu), axis=1)
    )
    ok[take[good]] = True
    kap[take[good]] = kappa[good]
    return ModalForm(
        ok,
        np.ascontiguousarray(phi[good].T[:, None, :]),
        np.ascontiguousarray(gam[good].transpose(1, 2, 0)),
        np.ascontiguousarray(cy[good].T),
        np.ascontiguousarray(cu[good].T),
        kap,
    )
