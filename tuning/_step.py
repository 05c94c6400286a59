"""The compiled kernel, as a template: ``N`` (states) and ``B`` (lanes) are fixed per variant.

`tuning._kernel.kernel` writes a copy of this file with other values of ``N`` and ``B`` into a
cache directory and imports it, so that every variant is a real module that numba compiles
once and caches on disk. Being constants, ``N`` and ``B`` let the short loops over states
unroll and the loops over the B candidates of a block vectorise.

``step_batch(phi, gam, cy, dy, cu, du, w, r, dt, norm, band, out, y_traj, u_traj)``:

phi : (N, N, S) float64
    State transition over one step, ``expm(A dt)``.
gam : (N, 2, S) float64
    Input matrix over one step (zero-order hold).
cy, cu : (N, S) float64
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
    Filled with the criteria; rows named by the constants below.
y_traj, u_traj : (S, K+1) float64, or (0, 0) to skip storing trajectories
"""

import numpy as np
from numba import njit

N = 7  # states: replaced per variant
B = 16  # lanes: replaced per variant

# rows of the criteria array the kernel fills
ISE, IAE, ITSE, ITAE, ZMAX, TPEAK, T10, T90, T100, TSETTLE, UMAX, YFINAL = range(12)
N_OUT = 12

# rows of the per-lane accumulators
A_ISE, A_IAE, A_ITSE, A_ITAE, A_ZMAX, A_KPEAK, A_UMAX, A_KOUT, A_DEVOUT, A_DEVIN = range(10)
A_HIT, A_K, A_ZA, A_ZB = 10, 13, 16, 19  # three rows each, for the 10 %, 90 % and 100 % levels
N_ACC = 22


@njit(cache=True, nogil=True, fastmath={"contract"}, error_model="numpy")
def step_batch(phi, gam, cy, dy, cu, du, w, r, dt, norm, band, out, y_traj, u_traj):
    S = phi.shape[2]
    K1 = w.shape[0]
    store = y_traj.shape[0] > 0
    half = 0.5 * dt
    inf = np.inf
    pb = np.zeros((N, N, B))
    gb = np.zeros((N, 2, B))
    cyb = np.zeros((N, B))
    cub = np.zeros((N, B))
    dyb = np.zeros((2, B))
    dub = np.zeros((2, B))
    x = np.zeros((N, B))
    xn = np.zeros((N, B))
    yk = np.zeros(B)
    uk = np.zeros(B)
    yprev = np.zeros(B)
    zprev = np.zeros(B)
    # per-lane accumulators; crossings are recorded branch-free and interpolated at the end
    acc = np.zeros((N_ACC, B))
    inv = 1.0 / norm
    thresholds = (0.1, 0.9, 1.0)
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
            for i in range(N):
                for j in range(N):
                    pb[i, j, s] = phi[i, j, c]
                gb[i, 0, s] = gam[i, 0, c]
                gb[i, 1, s] = gam[i, 1, c]
                cyb[i, s] = cy[i, c]
                cub[i, s] = cu[i, c]
            for j in range(2):
                dyb[j, s] = dy[j, c]
                dub[j, s] = du[j, c]
        x[:] = 0.0
        acc[:] = 0.0
        for k in range(K1):
            w0 = w[k, 0]
            w1 = w[k, 1]
            tk = k * dt
            fk = float(k)
            for s in range(B):
                ya = dyb[0, s] * w0 + dyb[1, s] * w1
                ua = dub[0, s] * w0 + dub[1, s] * w1
                for i in range(N):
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
                    z = yk[s] * inv
                    acc[A_UMAX, s] = abs(uk[s])
                    acc[A_ZMAX, s] = z
                    for q in range(3):
                        hit = z >= thresholds[q]
                        acc[A_HIT + q, s] = 1.0 if hit else 0.0
                        acc[A_K + q, s] = 0.0
                    dev = abs(z - 1.0)
                    acc[A_KOUT, s] = 0.0 if dev > band else -1.0
                    acc[A_DEVOUT, s] = dev
                    yprev[s] = yk[s]
                    zprev[s] = z
            else:
                rl = r[k - 1]  # the set-point held over [t_{k-1}, t_k]
                t0 = tk - dt
                for s in range(B):
                    y = yk[s]
                    z = y * inv
                    ea = rl - yprev[s]
                    eb = rl - y
                    ea2 = ea * ea
                    eb2 = eb * eb
                    aa = abs(ea)
                    ab = abs(eb)
                    acc[A_ISE, s] += half * (ea2 + eb2)
                    acc[A_IAE, s] += half * (aa + ab)
                    acc[A_ITSE, s] += half * (t0 * ea2 + tk * eb2)
                    acc[A_ITAE, s] += half * (t0 * aa + tk * ab)
                    acc[A_UMAX, s] = max(acc[A_UMAX, s], abs(uk[s]))
                    better = z > acc[A_ZMAX, s]
                    acc[A_ZMAX, s] = z if better else acc[A_ZMAX, s]
                    acc[A_KPEAK, s] = fk if better else acc[A_KPEAK, s]
                    zp = zprev[s]
                    for q in range(3):
                        hit = (acc[A_HIT + q, s] == 0.0) and (z >= thresholds[q])
                        acc[A_HIT + q, s] = 1.0 if hit else acc[A_HIT + q, s]
                        acc[A_K + q, s] = fk if hit else acc[A_K + q, s]
                        acc[A_ZA + q, s] = zp if hit else acc[A_ZA + q, s]
                        acc[A_ZB + q, s] = z if hit else acc[A_ZB + q, s]
                    dev = abs(z - 1.0)
                    out_ = dev > band
                    entering = (not out_) and (abs(zp - 1.0) > band)
                    acc[A_KOUT, s] = fk if out_ else acc[A_KOUT, s]
                    acc[A_DEVOUT, s] = dev if out_ else acc[A_DEVOUT, s]
                    acc[A_DEVIN, s] = dev if entering else acc[A_DEVIN, s]
                    yprev[s] = y
                    zprev[s] = z
            if k == K1 - 1:
                break
            for i in range(N):
                for s in range(B):
                    a = gb[i, 0, s] * w0 + gb[i, 1, s] * w1
                    for j in range(N):
                        a += pb[i, j, s] * x[j, s]
                    xn[i, s] = a
            for i in range(N):
                for s in range(B):
                    x[i, s] = xn[i, s]
        last = float(K1 - 1)
        for s in range(nb):
            c = b0 + s
            out[ISE, c] = acc[A_ISE, s]
            out[IAE, c] = acc[A_IAE, s]
            out[ITSE, c] = acc[A_ITSE, s]
            out[ITAE, c] = acc[A_ITAE, s]
            out[ZMAX, c] = acc[A_ZMAX, s]
            out[TPEAK, c] = acc[A_KPEAK, s] * dt
            out[UMAX, c] = acc[A_UMAX, s]
            out[YFINAL, c] = yprev[s]
            for q in range(3):
                kq = acc[A_K + q, s]
                if acc[A_HIT + q, s] == 0.0:
                    tq = inf
                elif kq == 0.0:
                    tq = 0.0
                else:
                    za = acc[A_ZA + q, s]
                    zb = acc[A_ZB + q, s]
                    tq = (kq - 1.0 + (thresholds[q] - za) / (zb - za)) * dt
                out[T10 + q, c] = tq
            kout = acc[A_KOUT, s]
            if kout < 0.0:
                out[TSETTLE, c] = 0.0
            elif kout == last:
                out[TSETTLE, c] = inf
            else:
                do = acc[A_DEVOUT, s]
                out[TSETTLE, c] = (kout + (do - band) / (do - acc[A_DEVIN, s])) * dt
