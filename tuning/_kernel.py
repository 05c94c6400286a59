"""The compiled time-stepping kernel: S discretised loops stepped at once, criteria on the fly.

Candidates are laid out last (arrays of shape (n, n, S)) and processed in blocks of `BLOCK`
so that the innermost loops run over contiguous candidates and vectorise; the block's
matrices stay in the L1 cache for the whole horizon.
"""

from __future__ import annotations

import numpy as np
from numba import njit

BLOCK = 32

# columns of the criteria array the kernel fills
ISE, IAE, ITSE, ITAE, ZMAX, TPEAK, T10, T90, T100, TSETTLE, UMAX, YFINAL = range(12)
N_OUT = 12


@njit(cache=True, fastmath=False)
def step_batch(phi, gam, cy, dy, cu, du, w, r, dt, norm, band, out, y_traj, u_traj):  # noqa: D417
    """Step S discrete loops over K+1 samples and accumulate the criteria.

    Parameters
    ----------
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
        Filled with the criteria; columns named by the module constants.
    y_traj, u_traj : (S, K+1) float64, or (0, 0) to skip storing trajectories
    """
    n = phi.shape[0]
    S = phi.shape[2]
    K1 = w.shape[0]
    store = y_traj.shape[0] > 0
    half = 0.5 * dt
    inf = np.inf
    x = np.zeros((n, BLOCK))
    xn = np.zeros((n, BLOCK))
    yprev = np.zeros(BLOCK)
    zprev = np.zeros(BLOCK)
    acc = np.zeros((N_OUT, BLOCK))
    for b0 in range(0, S, BLOCK):
        nb = min(BLOCK, S - b0)
        for i in range(n):
            for s in range(nb):
                x[i, s] = 0.0
        for s in range(nb):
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
            rl = r[k - 1] if k > 0 else r[0]
            for s in range(nb):
                c = b0 + s
                y = dy[0, c] * w0 + dy[1, c] * w1
                u = du[0, c] * w0 + du[1, c] * w1
                for i in range(n):
                    y += cy[i, c] * x[i, s]
                    u += cu[i, c] * x[i, s]
                if store:
                    y_traj[c, k] = y
                    u_traj[c, k] = u
                z = y / norm
                au = abs(u)
                if au > acc[UMAX, s]:
                    acc[UMAX, s] = au
                if z > acc[ZMAX, s]:
                    acc[ZMAX, s] = z
                    acc[TPEAK, s] = tk
                dev = abs(z - 1.0)
                if k == 0:
                    if z >= 0.1:
                        acc[T10, s] = 0.0
                    if z >= 0.9:
                        acc[T90, s] = 0.0
                    if z >= 1.0:
                        acc[T100, s] = 0.0
                    if dev <= band:
                        acc[TSETTLE, s] = 0.0
                else:
                    # trapezoid over [t_{k-1}, t_k], the set-point held at its left value
                    ea = rl - yprev[s]
                    eb = rl - y
                    acc[ISE, s] += half * (ea * ea + eb * eb)
                    acc[IAE, s] += half * (abs(ea) + abs(eb))
                    acc[ITSE, s] += half * ((tk - dt) * ea * ea + tk * eb * eb)
                    acc[ITAE, s] += half * ((tk - dt) * abs(ea) + tk * abs(eb))
                    zp = zprev[s]
                    dz = z - zp
                    if acc[T10, s] == inf and z >= 0.1:
                        acc[T10, s] = tk - dt + dt * (0.1 - zp) / dz
                    if acc[T90, s] == inf and z >= 0.9:
                        acc[T90, s] = tk - dt + dt * (0.9 - zp) / dz
                    if acc[T100, s] == inf and z >= 1.0:
                        acc[T100, s] = tk - dt + dt * (1.0 - zp) / dz
                    if dev > band:
                        acc[TSETTLE, s] = inf
                    else:
                        devp = abs(zp - 1.0)
                        if devp > band:
                            acc[TSETTLE, s] = tk - dt + dt * (devp - band) / (devp - dev)
                yprev[s] = y
                zprev[s] = z
            if k == K1 - 1:
                break
            for i in range(n):
                for s in range(nb):
                    c = b0 + s
                    xn[i, s] = gam[i, 0, c] * w0 + gam[i, 1, c] * w1
                for j in range(n):
                    for s in range(nb):
                        xn[i, s] += phi[i, j, b0 + s] * x[j, s]
            for i in range(n):
                for s in range(nb):
                    x[i, s] = xn[i, s]
        for s in range(nb):
            for q in range(N_OUT):
                out[q, b0 + s] = acc[q, s]
            out[YFINAL, b0 + s] = yprev[s]
