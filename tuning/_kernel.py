"""The compiled time-stepping kernel: S discretised loops stepped at once, criteria on the fly.

Candidates are laid out last (arrays of shape (n, n, S)) and processed in blocks of `BLOCK`:
the innermost loops run over the contiguous candidates of a block and vectorise, and the
block's matrices stay in the L1 cache for the whole horizon. The state dimension ``n`` is a
compile-time constant of each kernel (`kernel(n)`), so that the short loops over states unroll;
that is worth about 4× over a kernel with ``n`` known only at run time (measured in
``benchmarks/simulate_throughput.py``'s history, see the README).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache

import numpy as np
from numba import njit

BLOCK = 32

# rows of the criteria array a kernel fills
ISE, IAE, ITSE, ITAE, ZMAX, TPEAK, T10, T90, T100, TSETTLE, UMAX, YFINAL = range(12)
N_OUT = 12


def block_size(S: int) -> int:
    """Lanes per block for a batch of S candidates: 32, fewer for a small batch."""
    if S > 16:
        return 32
    if S > 4:
        return 8
    return 4 if S > 1 else 1


@cache
def kernel(n: int, block: int = BLOCK) -> Callable[..., None]:
    """The kernel for loops of ``n`` states, ``block`` candidates per block.

    Compiled on first use, once per process.

    The kernel's signature is ``(phi, gam, cy, dy, cu, du, w, r, dt, norm, band, out,
    y_traj, u_traj)``:

    phi : (n, n, S) float64
        State transition over one step, ``expm(A dt)``.
    gam : (n, 2, S) float64
        Input matrix over one step (zero-order hold).
    cy, cu : (n, S) float64
        Output rows of ``y`` and ``u``.
    dy, du : (2, S) float64
        Feedthrough of ``y`` and ``u``.
    w : (K+1, 2) float64
        Sampled inputs, held over each step.
    r : (K+1,) float64
        Set-point the error ``e = r − y`` is measured against.
    dt : float
        Step, s.
    norm : float
        The final set-point (1 when it is 0): step metrics use ``z = y / norm``.
    band : float
        Half-width of the settling band, relative (0.05 for ±5 %).
    out : (N_OUT, S) float64
        Filled with the criteria; rows named by the module constants.
    y_traj, u_traj : (S, K+1) float64, or (0, 0) to skip storing trajectories
    """
    B = block

    @njit(fastmath={"contract"}, error_model="numpy")
    def step_batch(phi, gam, cy, dy, cu, du, w, r, dt, norm, band, out, y_traj, u_traj):
        S = phi.shape[2]
        K1 = w.shape[0]
        store = y_traj.shape[0] > 0
        half = 0.5 * dt
        inf = np.inf
        pb = np.zeros((n, n, B))
        gb = np.zeros((n, 2, B))
        cyb = np.zeros((n, B))
        cub = np.zeros((n, B))
        dyb = np.zeros((2, B))
        dub = np.zeros((2, B))
        x = np.zeros((n, B))
        xn = np.zeros((n, B))
        yk = np.zeros(B)
        uk = np.zeros(B)
        yprev = np.zeros(B)
        zprev = np.zeros(B)
        acc = np.zeros((N_OUT, B))
        for b0 in range(0, S, B):
            nb = min(B, S - b0)
            # copy the block (zero-padded) so that every inner loop has B iterations
            pb[:] = 0.0
            gb[:] = 0.0
            cyb[:] = 0.0
            cub[:] = 0.0
            dyb[:] = 0.0
            dub[:] = 0.0
            for s in range(nb):
                c = b0 + s
                for i in range(n):
                    for j in range(n):
                        pb[i, j, s] = phi[i, j, c]
                    gb[i, 0, s] = gam[i, 0, c]
                    gb[i, 1, s] = gam[i, 1, c]
                    cyb[i, s] = cy[i, c]
                    cub[i, s] = cu[i, c]
                for j in range(2):
                    dyb[j, s] = dy[j, c]
                    dub[j, s] = du[j, c]
            x[:] = 0.0
            for s in range(B):
                acc[ISE, s] = 0.0
                acc[IAE, s] = 0.0
                acc[ITSE, s] = 0.0
                acc[ITAE, s] = 0.0
                acc[ZMAX, s] = -inf
                acc[TPEAK, s] = 0.0
                acc[T10, s] = inf
                acc[T90, s] = inf
                acc[T100, s] = inf
                acc[TSETTLE, s] = inf
                acc[UMAX, s] = 0.0
            for k in range(K1):
                w0 = w[k, 0]
                w1 = w[k, 1]
                tk = k * dt
                for s in range(B):
                    ya = dyb[0, s] * w0 + dyb[1, s] * w1
                    ua = dub[0, s] * w0 + dub[1, s] * w1
                    for i in range(n):
                        ya += cyb[i, s] * x[i, s]
                        ua += cub[i, s] * x[i, s]
                    yk[s] = ya
                    uk[s] = ua
                if store:
                    for s in range(nb):
                        y_traj[b0 + s, k] = yk[s]
                        u_traj[b0 + s, k] = uk[s]
                if k == 0:
                    for s in range(B):
                        z = yk[s] / norm
                        acc[UMAX, s] = abs(uk[s])
                        acc[ZMAX, s] = z
                        acc[T10, s] = 0.0 if z >= 0.1 else inf
                        acc[T90, s] = 0.0 if z >= 0.9 else inf
                        acc[T100, s] = 0.0 if z >= 1.0 else inf
                        acc[TSETTLE, s] = 0.0 if abs(z - 1.0) <= band else inf
                        yprev[s] = yk[s]
                        zprev[s] = z
                else:
                    rl = r[k - 1]  # the set-point held over [t_{k-1}, t_k]
                    t0 = tk - dt
                    for s in range(B):
                        y = yk[s]
                        z = y / norm
                        ea = rl - yprev[s]
                        eb = rl - y
                        ea2 = ea * ea
                        eb2 = eb * eb
                        aa = abs(ea)
                        ab = abs(eb)
                        acc[ISE, s] += half * (ea2 + eb2)
                        acc[IAE, s] += half * (aa + ab)
                        acc[ITSE, s] += half * (t0 * ea2 + tk * eb2)
                        acc[ITAE, s] += half * (t0 * aa + tk * ab)
                        au = abs(uk[s])
                        if au > acc[UMAX, s]:
                            acc[UMAX, s] = au
                        if z > acc[ZMAX, s]:
                            acc[ZMAX, s] = z
                            acc[TPEAK, s] = tk
                        zp = zprev[s]
                        dz = z - zp
                        if acc[T10, s] == inf and z >= 0.1:
                            acc[T10, s] = t0 + dt * (0.1 - zp) / dz
                        if acc[T90, s] == inf and z >= 0.9:
                            acc[T90, s] = t0 + dt * (0.9 - zp) / dz
                        if acc[T100, s] == inf and z >= 1.0:
                            acc[T100, s] = t0 + dt * (1.0 - zp) / dz
                        dev = abs(z - 1.0)
                        devp = abs(zp - 1.0)
                        if dev > band:
                            acc[TSETTLE, s] = inf
                        elif devp > band:
                            acc[TSETTLE, s] = t0 + dt * (devp - band) / (devp - dev)
                        yprev[s] = y
                        zprev[s] = z
                if k == K1 - 1:
                    break
                for i in range(n):
                    for s in range(B):
                        a = gb[i, 0, s] * w0 + gb[i, 1, s] * w1
                        for j in range(n):
                            a += pb[i, j, s] * x[j, s]
                        xn[i, s] = a
                for i in range(n):
                    for s in range(B):
                        x[i, s] = xn[i, s]
            for s in range(nb):
                for q in range(N_OUT):
                    out[q, b0 + s] = acc[q, s]
                out[YFINAL, b0 + s] = yprev[s]

    return step_batch
