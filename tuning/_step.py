"""The compiled kernels, as a template: ``N`` (states), ``B`` (lanes), ``M`` (inputs) per variant.

`tuning._kernel` writes a copy of this file with other values of ``N``, ``B`` and ``M`` into a
cache directory and imports it, so that every variant is a real module that numba compiles
once and caches on disk. Being constants, they let the short loops over states and inputs
unroll and the loops over the B candidates (lanes) of a block vectorise.

Two kernels, one set of criteria (`_measure_first`, `_measure`, `_finish`, shared by both so
that the two paths cannot disagree on a criterion):

``step_batch(phi, gam, cy, dy, cu, du, w, r, dt, norm, band, k_load, out, y_traj, u_traj)``
    the exact linear path: ``x_{k+1} = phi x_k + gam w_k``, ``y_k = cy x_k + dy w_k``,
    ``u_k = cu x_k + du w_k``.

phi : (N, N, S) float64
    State transition over one step, ``expm(A dt)``; in a modal variant (``MODAL = 1``),
    ``(NC, 1, S)``: the entries of its block-diagonal form (`_advance_modal`), and then
    ``x`` are modal coordinates, ``gam``, ``cy`` and ``cu`` those of the modal form.
gam : (N, M, S) float64
    Input matrix over one step (zero-order hold).
cy, cu : (N, S) float64
    Output rows of ``y`` and ``u``.
dy, du : (M, S) float64
    Feedthrough of ``y`` and ``u``.
w : (K+1, M) float64, read-only
    Sampled inputs, held over each step.
r : (K+1,) float64, read-only
    Set-point the error ``e = r − y`` is measured against.
dt : float
    Step, s.
norm : float
    The final set-point (1 when it is 0): step metrics use ``z = y / norm``.
band : float
    Half-width of the settling band, relative (0.05 for ±5 %).
k_load : int
    First sample of the load response: `IAE_LOAD` integrates over the steps
    ``[t_{k-1}, t_k]`` with ``k - 1 >= k_load`` (K+1 or more: no load, 0).
out : (N_OUT, S) float64
    Filled with the criteria; rows named by the constants below.
y_traj, u_traj : (S, K+1) float64, or (0, 0) to skip storing trajectories

``step_sampled(phi, gv, gw, cy, dyv, dyw, cu, duv, duw, cm, dmv, dmw, ctrl, w, r, noise, lim,
aw, d, m, dt, norm, band, k_load, out, y_traj, u_traj)``
    the sampled-data path: a digital PID with saturation, rate limit, anti-windup and a
    delay line of ``d`` samples driving a process discretised by zero-order hold over ``dt``.
    The process state ``x`` (N) has the inputs ``a_k`` (the applied command, held) and
    ``w_k = [road_k, load_k]``: ``x_{k+1} = phi x_k + gv a_k + gw w_k``. At sample k:
    ``y_k = cy x_k + dyv a_k + dyw w_k`` (plant output), ``u_k = cu x_k + duv a_k + duw w_k``
    (actuator force) and the measurement ``ym_k = cm x_k + dmv a_{k-1} + dmw w_k + noise_k``,
    taken before the controller acts (``a_{-1} = 0``). The controller runs when
    ``k % m == 0`` and holds its command in between; with ``e_k = r_k − ym_k`` and everything
    at rest before t = 0 (previous controller-sample values zero before the first run)::

        P = kp e_k
        D = ad D_prev + bd (beta (r_k − r_prev) − (ym_k − ym_prev))
        v = P + I + D
        c = min(max(v, low), high);  c = min(max(c, c_prev − dmax), c_prev + dmax)
        I += ki e_k                               (aw = 0, none)
        I += 0 if c != v and ki e_k (v − c) > 0 else ki e_k     (aw = 1, clamping)
        I += ki e_k + kt (c − v)                  (aw = 2, back-calculation)

    and the command is applied ``d`` samples later: ``a_k = c_{k−d}`` (0 for k < d). The
    criteria are those of ``y_k`` against ``r_k`` and of ``u_k``, as in ``step_batch``.

The process is the same for every candidate (only the controller differs), so its matrices
are given once, without a candidate axis:

phi : (N, N) float64
gv : (N,) float64
    Input column of the command ``a``.
gw : (N, 2) float64
    Input columns of road and load.
cy, cu, cm : (N,) float64
    Output rows of ``y``, ``u`` and the measurement ``ym``.
dyv, duv, dmv : float
    Feedthrough of the command.
dyw, duw, dmw : (2,) float64
    Feedthrough of road and load.
ctrl : (6, S) float64
    Rows ``kp, ki, ad, bd, beta, kt`` of the digital PID, already scaled by its period
    ``h = m dt`` (``ki`` per sample, ``kt`` per sample).
w : (K+1, 2) float64, read-only
    Road and load samples (the load already shifted by the plant's delay).
r, noise : (K+1,) float64, read-only
    Set-point and measurement noise.
lim : (3,) float64
    ``low, high, dmax`` (units of u; ``dmax`` per controller sample); ±inf for no limit.
aw, d, m, k_load : int
    Anti-windup mode (0, 1, 2), delay in samples (>= 0), controller period in samples
    (>= 1), first sample of the load response.
dt, norm, band, out, y_traj, u_traj
    As in ``step_batch``.
"""

import numpy as np
from numba import njit

N = 7  # states: replaced per variant
B = 16  # lanes: replaced per variant
M = 2  # input columns of the linear kernel: replaced per variant
MODAL = 0  # 1: the linear kernel steps a modal form (`_advance_modal`): replaced per variant
NB = N // 2  # 2 x 2 blocks of the modal form
NC = 4 * NB + N % 2  # its coefficients: the blocks' entries row by row, then a 1 x 1 block

# rows of the criteria array the kernels fill
ISE, IAE, ITSE, ITAE, ZMAX, TPEAK, T10, T90, T100, TSETTLE, UMAX, YFINAL = range(12)
IAE_LOAD, USQ = 12, 13  # ∫|r − y| dt from sample k_load on; ∫u² dt
N_OUT = 14

# rows of the per-lane accumulators. The crossings of the 10 %, 90 %, 100 % levels and the
# entries into the settling band are rare events: each step tests them with one compare per
# lane (z against the lane's next level A_LEV, the band), and only a step where some lane of
# the block has an event visits the lanes one by one to record it (`_events`).
A_ISE, A_IAE, A_ITSE, A_ITAE, A_ZMAX, A_KPEAK, A_UMAX, A_KOUT, A_DEVOUT, A_DEVIN = range(10)
A_K, A_ZA, A_ZB = 10, 13, 16  # three rows each, for the 10 %, 90 % and 100 % levels
A_IAEL, A_USQ, A_NH, A_LEV = 19, 20, 21, 22  # A_NH: levels reached so far; A_LEV: the next one
N_ACC = 23

_OPTS = {"cache": True, "nogil": True, "fastmath": {"contract"}, "error_model": "numpy"}


@njit(inline="always")
def _level(q):
    """The q-th crossing level of ``z``: 10 %, 90 %, 100 % (inf past the last)."""
    return 0.1 if q == 0 else (0.9 if q == 1 else (1.0 if q == 2 else np.inf))


@njit(inline="always")
def _measure_first(acc, yb, ub, cur, inv, band):
    """Start the criteria of a block at sample 0 from its outputs ``yb[cur]``, ``ub[cur]``.

    The levels are increasing, so the levels reached by sample k are those at or below the
    running maximum of z: a prefix, counted by A_NH.
    """
    for s in range(B):
        z = yb[cur, s] * inv
        for a in range(N_ACC):
            acc[a, s] = 0.0
        acc[A_UMAX, s] = abs(ub[cur, s])
        acc[A_ZMAX, s] = z
        nh = 0
        for q in range(3):
            nh = q + 1 if z >= _level(q) else nh
        acc[A_NH, s] = nh
        acc[A_LEV, s] = _level(nh)
        acc[A_KOUT, s] = -1.0  # in the band at the last entry (none yet)


@njit(inline="always")
def _measure(acc, yb, ub, cur, prv, k, dt, rl, inv, band, load):
    """Add the step [t_{k-1}, t_k] (k >= 1) to the criteria of a block (trapezoid rule).

    ``yb[cur]``, ``ub[cur]`` hold the outputs at sample k, ``yb[prv]``, ``ub[prv]`` at
    sample k − 1; ``rl`` is the set-point held over the step; ``load`` is 1 when the step
    counts for `IAE_LOAD`, else 0.
    """
    half = 0.5 * dt
    tk = k * dt
    t0 = tk - dt
    fk = float(k)
    hl = half * load
    nev = 0
    for s in range(B):
        y = yb[cur, s]
        u = ub[cur, s]
        up = ub[prv, s]
        z = y * inv
        zp = yb[prv, s] * inv
        ea = rl - yb[prv, s]
        eb = rl - y
        ea2 = ea * ea
        eb2 = eb * eb
        aa = abs(ea)
        ab = abs(eb)
        acc[A_ISE, s] += half * (ea2 + eb2)
        acc[A_IAE, s] += half * (aa + ab)
        acc[A_ITSE, s] += half * (t0 * ea2 + tk * eb2)
        acc[A_ITAE, s] += half * (t0 * aa + tk * ab)
        acc[A_IAEL, s] += hl * (aa + ab)
        acc[A_USQ, s] += half * (up * up + u * u)
        acc[A_UMAX, s] = max(acc[A_UMAX, s], abs(u))
        better = z > acc[A_ZMAX, s]
        acc[A_ZMAX, s] = z if better else acc[A_ZMAX, s]
        acc[A_KPEAK, s] = fk if better else acc[A_KPEAK, s]
        entering = (not (abs(z - 1.0) > band)) & (abs(zp - 1.0) > band)
        nev += 1 if (z >= acc[A_LEV, s]) | entering else 0
    if nev > 0:
        _events(acc, yb, cur, prv, fk, inv, band)


@njit(inline="always")
def _events(acc, yb, cur, prv, fk, inv, band):
    """Record the level crossings and band entries of step k, lane by lane (rare)."""
    for s in range(B):
        z = yb[cur, s] * inv
        zp = yb[prv, s] * inv
        nh = int(acc[A_NH, s])
        while nh < 3 and z >= _level(nh):
            acc[A_K + nh, s] = fk
            acc[A_ZA + nh, s] = zp
            acc[A_ZB + nh, s] = z
            nh += 1
        acc[A_NH, s] = nh
        acc[A_LEV, s] = _level(nh)
        dev = abs(z - 1.0)
        devp = abs(zp - 1.0)
        if not (dev > band) and devp > band:
            acc[A_KOUT, s] = fk - 1.0  # the last sample out of the band, so far
            acc[A_DEVOUT, s] = devp
            acc[A_DEVIN, s] = dev


@njit(inline="always")
def _finish(acc, yb, ub, cur, out, b0, nb, dt, inv, band):
    """Write the criteria of the block's ``nb`` real lanes into ``out[:, b0:b0+nb]``."""
    inf = np.inf
    for s in range(nb):
        c = b0 + s
        out[ISE, c] = acc[A_ISE, s]
        out[IAE, c] = acc[A_IAE, s]
        out[ITSE, c] = acc[A_ITSE, s]
        out[ITAE, c] = acc[A_ITAE, s]
        out[IAE_LOAD, c] = acc[A_IAEL, s]
        out[USQ, c] = acc[A_USQ, s]
        out[ZMAX, c] = acc[A_ZMAX, s]
        out[TPEAK, c] = acc[A_KPEAK, s] * dt
        out[UMAX, c] = acc[A_UMAX, s]
        out[YFINAL, c] = yb[cur, s]
        nh = acc[A_NH, s]
        for q in range(3):
            kq = acc[A_K + q, s]
            if q >= nh:
                tq = inf
            elif kq == 0.0:
                tq = 0.0
            else:
                za = acc[A_ZA + q, s]
                zb = acc[A_ZB + q, s]
                tq = (kq - 1.0 + (_level(q) - za) / (zb - za)) * dt
            out[T10 + q, c] = tq
        kout = acc[A_KOUT, s]
        if abs(yb[cur, s] * inv - 1.0) > band:  # out of the band at the end
            out[TSETTLE, c] = inf
        elif kout < 0.0:  # never out of it
            out[TSETTLE, c] = 0.0
        else:
            do = acc[A_DEVOUT, s]
            out[TSETTLE, c] = (kout + (do - band) / (do - acc[A_DEVIN, s])) * dt


@njit(inline="always")
def _input_terms(gb, dyb, dub, wv, gwb, fy, fu):
    """The input terms of a block for the inputs ``wv``, per lane.

    ``gwb = gam wv``, ``fy = dy wv``, ``fu = du wv``, summed in the order of the columns.
    """
    for s in range(B):
        for i in range(N):
            a = gb[i, 0, s] * wv[0]
            for j in range(1, M):
                a += gb[i, j, s] * wv[j]
            gwb[i, s] = a
        ya = dyb[0, s] * wv[0]
        ua = dub[0, s] * wv[0]
        for j in range(1, M):
            ya += dyb[j, s] * wv[j]
            ua += dub[j, s] * wv[j]
        fy[s] = ya
        fu[s] = ua


@njit(inline="always")
def _outputs(x, dst, s, fy, fu, cyb, cub, yb, ub, prv):
    """``y`` and ``u`` of lane ``s`` from its new state ``x[dst:dst+N]``, into row ``prv``."""
    ya = fy[s]
    ua = fu[s]
    for i in range(N):
        ya += cyb[i, s] * x[dst + i, s]
        ua += cub[i, s] * x[dst + i, s]
    yb[prv, s] = ya
    ub[prv, s] = ua


@njit(inline="always")
def _advance(x, src, dst, pb, gwb, fy, fu, cyb, cub, yb, ub, prv):
    """One step of the linear kernel for a block of lanes.

    ``x[dst:dst+N] = phi x[src:src+N] + gam w_k``, then ``y`` and ``u`` of the new state into
    row ``prv`` of ``yb``, ``ub`` while it is in registers (`_outputs`).
    """
    for s in range(B):
        for i in range(N):
            a = gwb[i, s]
            for j in range(N):
                a += pb[i, j, s] * x[src + j, s]
            x[dst + i, s] = a
        _outputs(x, dst, s, fy, fu, cyb, cub, yb, ub, prv)


@njit(inline="always")
def _advance_modal(x, src, dst, pb, gwb, fy, fu, cyb, cub, yb, ub, prv):
    """One step of the linear kernel in a modal form: `_advance` with a block-diagonal Φ.

    Φ has ``NB`` 2 × 2 blocks on its diagonal, then (N odd) a 1 × 1 block; ``pb[:, 0]`` holds
    their ``NC`` entries (each block row by row). ``x`` are the modal coordinates.
    """
    for s in range(B):
        for b in range(NB):
            i = 2 * b
            p = x[src + i, s]
            q = x[src + i + 1, s]
            x[dst + i, s] = gwb[i, s] + pb[4 * b, 0, s] * p + pb[4 * b + 1, 0, s] * q
            x[dst + i + 1, s] = gwb[i + 1, s] + pb[4 * b + 2, 0, s] * p + pb[4 * b + 3, 0, s] * q
        if N % 2 == 1:
            x[dst + N - 1, s] = gwb[N - 1, s] + pb[4 * NB, 0, s] * x[src + N - 1, s]
        _outputs(x, dst, s, fy, fu, cyb, cub, yb, ub, prv)


@njit(inline="always")
def _advance_process(x, src, dst, phi, gv, gw, st, w0, w1):
    """One step of the sampled-data kernel's process for a block of lanes.

    ``x[dst:dst+N] = phi x[src:src+N] + gv a_k + gw w_k``, with the command ``a_k`` in
    ``st[4]`` and the process's matrices shared by all lanes.
    """
    for s in range(B):
        for i in range(N):
            a = gv[i] * st[4, s] + gw[i, 0] * w0 + gw[i, 1] * w1
            for j in range(N):
                a += phi[i, j] * x[src + j, s]
            x[dst + i, s] = a


@njit(inline="always")
def _store(traj, vb, cur, b0, nb, k):
    for s in range(nb):
        traj[b0 + s, k] = vb[cur, s]


@njit(**_OPTS)
def step_batch(phi, gam, cy, dy, cu, du, w, r, dt, norm, band, k_load, out, y_traj, u_traj):
    S = phi.shape[2]
    K1 = w.shape[0]
    store = y_traj.shape[0] > 0
    pb = np.zeros((NC, 1, B)) if MODAL else np.zeros((N, N, B))
    gb = np.zeros((N, M, B))
    cyb = np.zeros((N, B))
    cub = np.zeros((N, B))
    dyb = np.zeros((M, B))
    dub = np.zeros((M, B))
    # x_k and x_{k+1} in rows 0..N-1 and N..2N-1, by turns (even k: x_k in the first half).
    # One array, read and written at constant offsets in each inlined copy of `_advance`,
    # so that the compiler sees that the new state's stores cannot alias the old state's
    # loads and keeps x_k in registers; nothing is copied back.
    x = np.zeros((2 * N, B))
    yb = np.zeros((2, B))  # y at samples k − 1 and k, alternately in rows 0 and 1
    ub = np.zeros((2, B))
    wn = np.zeros(M)  # the inputs of the last sample read
    gwb = np.zeros((N, B))  # gam w_k per lane
    gw1 = np.zeros((N, B))  # gam w_{k+1} per lane, when the inputs change
    fy = np.zeros(B)  # dy w_{k+1}, du w_{k+1} per lane
    fu = np.zeros(B)
    acc = np.zeros((N_ACC, B))
    inv = 1.0 / norm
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
            if MODAL:
                for j in range(NC):
                    pb[j, 0, s] = phi[j, 0, c]
            for i in range(N):
                if not MODAL:
                    for j in range(N):
                        pb[i, j, s] = phi[i, j, c]
                for j in range(M):
                    gb[i, j, s] = gam[i, j, c]
                cyb[i, s] = cy[i, c]
                cub[i, s] = cu[i, c]
            for j in range(M):
                dyb[j, s] = dy[j, c]
                dub[j, s] = du[j, c]
        x[:] = 0.0
        for j in range(M):
            wn[j] = w[0, j]
        _input_terms(gb, dyb, dub, wn, gwb, fy, fu)
        for s in range(B):  # x_0 = 0
            yb[0, s] = fy[s]
            ub[0, s] = fu[s]
        cur = 0
        for k in range(K1):
            prv = 1 - cur
            if store:
                _store(y_traj, yb, cur, b0, nb, k)
                _store(u_traj, ub, cur, b0, nb, k)
            if k == 0:
                _measure_first(acc, yb, ub, cur, inv, band)
            else:
                load = 1.0 if k - 1 >= k_load else 0.0
                _measure(acc, yb, ub, cur, prv, k, dt, r[k - 1], inv, band, load)
            if k == K1 - 1:
                break
            # gwb holds gam w_k; fy, fu become dy w_{k+1}, du w_{k+1} (recomputed only
            # when the inputs change: piecewise-constant inputs mostly do not)
            changed = False
            for j in range(M):
                v = w[k + 1, j]
                changed |= not (v == wn[j])
                wn[j] = v
            if changed:
                _input_terms(gb, dyb, dub, wn, gw1, fy, fu)
            # x_{k+1} into the other half of x (no copy back): the halves alternate with
            # k, each parity its own inlined copy with constant offsets
            if MODAL:
                if k % 2 == 0:
                    _advance_modal(x, 0, N, pb, gwb, fy, fu, cyb, cub, yb, ub, prv)
                else:
                    _advance_modal(x, N, 0, pb, gwb, fy, fu, cyb, cub, yb, ub, prv)
            elif k % 2 == 0:
                _advance(x, 0, N, pb, gwb, fy, fu, cyb, cub, yb, ub, prv)
            else:
                _advance(x, N, 0, pb, gwb, fy, fu, cyb, cub, yb, ub, prv)
            if changed:  # gam w_{k+1}, for the next step
                for i in range(N):
                    for s in range(B):
                        gwb[i, s] = gw1[i, s]
            cur = prv
        _finish(acc, yb, ub, cur, out, b0, nb, dt, inv, band)


@njit(**_OPTS)
def step_sampled(
    phi,
    gv,
    gw,
    cy,
    dyv,
    dyw,
    cu,
    duv,
    duw,
    cm,
    dmv,
    dmw,
    ctrl,
    w,
    r,
    noise,
    lim,
    aw,
    d,
    m,
    dt,
    norm,
    band,
    k_load,
    out,
    y_traj,
    u_traj,
):
    S = ctrl.shape[1]
    K1 = w.shape[0]
    store = y_traj.shape[0] > 0
    low = lim[0]
    high = lim[1]
    dmax = lim[2]
    D1 = d + 1
    # the process is the same for every lane: its coefficients are read as scalars and
    # broadcast over the lanes (a few hundred bytes, in L1 for the whole run)
    fy0 = dyw[0]
    fy1 = dyw[1]
    fu0 = duw[0]
    fu1 = duw[1]
    fm0 = dmw[0]
    fm1 = dmw[1]
    cb = np.zeros((6, B))  # kp, ki, ad, bd, beta, kt
    x = np.zeros((2 * N, B))  # x_k and x_{k+1} in rows 0..N-1 and N..2N-1, by turns
    yb = np.zeros((2, B))
    ub = np.zeros((2, B))
    # controller state per lane: I, D, ym_prev, c (held, after limits), applied a_{k-1}
    st = np.zeros((5, B))
    hist = np.zeros((D1, B))  # delay line: c_j at slot j % (d + 1)
    acc = np.zeros((N_ACC, B))
    inv = 1.0 / norm
    for b0 in range(0, S, B):
        nb = min(B, S - b0)
        cb[:] = 0.0
        for s in range(nb):
            for j in range(6):
                cb[j, s] = ctrl[j, b0 + s]
        x[:] = 0.0
        st[:] = 0.0
        hist[:] = 0.0
        r_prev = 0.0
        cur = 0
        for k in range(K1):
            prv = 1 - cur
            w0 = w[k, 0]
            w1 = w[k, 1]
            rk = r[k]
            xo = (k % 2) * N  # x_k is in rows xo..xo+N-1 (see the update below)
            if k % m == 0:
                nk = noise[k]
                dr = rk - r_prev
                for s in range(B):
                    ym = dmv * st[4, s] + fm0 * w0 + fm1 * w1 + nk
                    for i in range(N):
                        ym += cm[i] * x[xo + i, s]
                    e = rk - ym
                    dd = cb[2, s] * st[1, s] + cb[3, s] * (cb[4, s] * dr - (ym - st[2, s]))
                    v = cb[0, s] * e + st[0, s] + dd
                    cp = st[3, s]
                    c = min(max(v, low), high)
                    c = min(max(c, cp - dmax), cp + dmax)
                    delta = cb[1, s] * e
                    if aw == 1:
                        delta = 0.0 if (c != v and delta * (v - c) > 0.0) else delta
                    elif aw == 2:
                        delta += cb[5, s] * (c - v)
                    st[0, s] += delta
                    st[1, s] = dd
                    st[2, s] = ym
                    st[3, s] = c
                r_prev = rk
            slot_in = k % D1
            slot_out = (k + 1) % D1  # c_{k-d}: never written yet while k < d, so 0
            for s in range(B):
                hist[slot_in, s] = st[3, s]
            for s in range(B):
                a = hist[slot_out, s]
                st[4, s] = a
                ya = dyv * a + fy0 * w0 + fy1 * w1
                ua = duv * a + fu0 * w0 + fu1 * w1
                for i in range(N):
                    ya += cy[i] * x[xo + i, s]
                    ua += cu[i] * x[xo + i, s]
                yb[cur, s] = ya
                ub[cur, s] = ua
            if store:
                _store(y_traj, yb, cur, b0, nb, k)
                _store(u_traj, ub, cur, b0, nb, k)
            if k == 0:
                _measure_first(acc, yb, ub, cur, inv, band)
            else:
                load = 1.0 if k - 1 >= k_load else 0.0
                _measure(acc, yb, ub, cur, prv, k, dt, r[k - 1], inv, band, load)
            if k == K1 - 1:
                break
            # x_{k+1} into the other half of x, as in step_batch
            if k % 2 == 0:
                _advance_process(x, 0, N, phi, gv, gw, st, w0, w1)
            else:
                _advance_process(x, N, 0, phi, gv, gw, st, w0, w1)
            cur = prv
        _finish(acc, yb, ub, cur, out, b0, nb, dt, inv, band)
