"""The compiled kernels of `tuning._step` against plain NumPy/Python loops of their equations.

The references below are written from the equations in `tuning._step`'s docstring, one lane
at a time, and compute every criterion from the whole trajectories afterwards (argmax, first
index over a level, last index out of the band), not by the kernels' running accumulators.

Tolerances. The runs are short (K = 240 steps) and the loops contract (the processes'
spectral radius <= 0.95, the PIDs well inside their stability margin), so a rounding error
made at one step is not amplified: each output is a sum of
about 3 N + 6 products per step in a different order than NumPy's, and the error over the
run is bounded by K (3 N + 6) eps max|y| ~ 240 * 15 * 2.2e-16 = 8e-13 of the largest value
(`REL`, 1e-12, covers it). A crossing time is interpolated between two samples: its error is
the error of z over the slope of z, dt * REL * max|z| / |z_k − z_{k−1}|, which `_tol_time`
adds per crossing.
"""

import numpy as np
import pytest
from scipy.linalg import expm

from tuning import _kernel as kern

from conftest import PAPER

REL = 1e-12  # relative rounding bound of these short runs, see the module docstring
K1 = 241  # samples: K = 240 steps
DT = 0.05  # s
BAND = 0.05
ROWS = {
    "ise": kern.ISE,
    "iae": kern.IAE,
    "itse": kern.ITSE,
    "itae": kern.ITAE,
    "zmax": kern.ZMAX,
    "tpeak": kern.TPEAK,
    "t10": kern.T10,
    "t90": kern.T90,
    "t100": kern.T100,
    "tsettle": kern.TSETTLE,
    "umax": kern.UMAX,
    "yfinal": kern.YFINAL,
    "iae_load": kern.IAE_LOAD,
    "usq": kern.USQ,
}


def _stable(rng, n, S, radius=0.95):
    """S random state transitions (n, n, S) with real eigenvalues in (0.5, radius)."""
    out = np.empty((n, n, S))
    for s in range(S):
        V = np.eye(n) + 0.3 * rng.standard_normal((n, n))
        lam = rng.uniform(0.5, radius, n)
        out[:, :, s] = V @ np.diag(lam) @ np.linalg.inv(V)
    return out


def criteria(y, u, r, norm, k_load, dt=DT, band=BAND):
    """Every criterion of one lane from its trajectories; and the tolerance of each."""
    K = y.size - 1
    t = np.arange(K + 1) * dt
    rl = r[:-1]  # the set-point held over each step [t_{k-1}, t_k]
    ea, eb = rl - y[:-1], rl - y[1:]
    z = y / norm
    c = {
        "ise": np.sum(dt / 2 * (ea**2 + eb**2)),
        "iae": np.sum(dt / 2 * (abs(ea) + abs(eb))),
        "itse": np.sum(dt / 2 * (t[:-1] * ea**2 + t[1:] * eb**2)),
        "itae": np.sum(dt / 2 * (t[:-1] * abs(ea) + t[1:] * abs(eb))),
        "zmax": z.max(),
        "tpeak": np.argmax(z) * dt,
        "umax": np.abs(u).max(),
        "yfinal": y[-1],
        "iae_load": np.sum((dt / 2 * (abs(ea) + abs(eb)))[k_load:]),
        "usq": np.trapezoid(u**2, dx=dt),
    }
    zscale = np.abs(z).max()
    tol = {k: REL * abs(v) + 1e-300 for k, v in c.items()}
    # integrals of errors: the rounding of y times the integrand's scale over the horizon
    escale = np.abs(r[:, None] - y[None, :]).max()
    for k, p in (("ise", 2), ("iae", 1), ("itse", 2), ("itae", 1), ("iae_load", 1)):
        wt = t[-1] if k in ("itse", "itae") else 1.0
        tol[k] = REL * escale**p * t[-1] * wt * 4
    tol["usq"] = REL * np.abs(u).max() ** 2 * t[-1] * 4
    tol["tpeak"] = 0.0  # an index: exact unless the maximum is a tie within rounding
    for name, level in (("t10", 0.1), ("t90", 0.9), ("t100", 1.0)):
        above = np.flatnonzero(z >= level)
        if above.size == 0:
            c[name], tol[name] = np.inf, 0.0
        elif above[0] == 0:
            c[name], tol[name] = 0.0, 0.0
        else:
            k = above[0]
            slope = z[k] - z[k - 1]
            c[name] = (k - 1 + (level - z[k - 1]) / slope) * dt
            tol[name] = _tol_time(dt, zscale, slope)
    dev = np.abs(z - 1.0)
    out = np.flatnonzero(dev > band)
    if out.size == 0:
        c["tsettle"], tol["tsettle"] = 0.0, 0.0
    elif out[-1] == K:
        c["tsettle"], tol["tsettle"] = np.inf, 0.0
    else:
        k = out[-1]
        slope = dev[k] - dev[k + 1]
        c["tsettle"] = (k + (dev[k] - band) / slope) * dt
        tol["tsettle"] = _tol_time(dt, zscale, slope)
    return c, tol


def _tol_time(dt, zscale, slope):
    """Error of an interpolated crossing time: z's rounding over its slope, plus the time's."""
    return dt * 4 * REL * zscale / abs(slope) + REL * 1e3 * dt


def assert_criteria(out, y, u, r, norm, k_load):
    for s in range(y.shape[0]):
        ref, tol = criteria(y[s], u[s], r, norm, k_load)
        for name, row in ROWS.items():
            got = out[row, s]
            if np.isinf(ref[name]):
                assert got == ref[name], (name, s)
            else:
                assert abs(got - ref[name]) <= tol[name], (name, s, got, ref[name], tol[name])


def assert_traj(got, ref):
    scale = np.abs(ref).max()
    assert np.max(np.abs(got - ref)) <= REL * scale


# ---------------------------------------------------------------- the linear kernel


def linear_reference(phi, gam, cy, dy, cu, du, w):
    """x_{k+1} = phi x_k + gam w_k, y = cy x + dy w, u = cu x + du w, lane by lane."""
    N, _, S = phi.shape
    K1_ = w.shape[0]
    y = np.empty((S, K1_))
    u = np.empty((S, K1_))
    for s in range(S):
        x = np.zeros(N)
        for k in range(K1_):
            y[s, k] = cy[:, s] @ x + dy[:, s] @ w[k]
            u[s, k] = cu[:, s] @ x + du[:, s] @ w[k]
            x = phi[:, :, s] @ x + gam[:, :, s] @ w[k]
    return y, u


def run_linear(phi, gam, cy, dy, cu, du, w, r, norm, k_load, block, store=True):
    N, M, S = gam.shape
    out = np.empty((kern.N_OUT, S))
    ys = np.empty((S, w.shape[0])) if store else np.empty((0, 0))
    us = np.empty((S, w.shape[0])) if store else np.empty((0, 0))
    w = np.ascontiguousarray(w)
    w.flags.writeable = False
    r = np.ascontiguousarray(r)
    r.flags.writeable = False
    kern.kernel(N, block, M)(
        phi, gam, cy, dy, cu, du, w, r, DT, norm, BAND, np.int64(k_load), out, ys, us
    )
    return out, ys, us


def linear_case(rng, N, M, S):
    """Random stable loops whose first input column is a unit set-point step with DC gain 1."""
    phi = _stable(rng, N, S)
    gam = rng.standard_normal((N, M, S)) * 0.2
    cy = rng.standard_normal((N, S))
    cu = rng.standard_normal((N, S))
    dy = rng.standard_normal((M, S)) * 0.1
    du = rng.standard_normal((M, S))
    for s in range(S):  # scale the set-point column so that y settles at r (DC gain 1)
        g = cy[:, s] @ np.linalg.solve(np.eye(N) - phi[:, :, s], gam[:, 0, s]) + dy[0, s]
        gam[:, 0, s] /= g
        dy[0, s] /= g
    w = np.zeros((K1, M))
    w[:, 0] = 1.0  # set-point
    w[:, 1:] = 0.05 * rng.standard_normal((K1, M - 1))  # road, load, noise
    w[100:, 2 % M] += 0.3  # a load step at k = 100 (column 2 when M > 2)
    return phi, gam, cy, dy, cu, du, w


@pytest.mark.parametrize("M", [2, 3, 4])
@pytest.mark.parametrize("S", [1, 5, 21])
def test_linear_kernel_matches_numpy_loop(M, S):
    rng = np.random.default_rng(10 * M + S)
    N = 4
    case = linear_case(rng, N, M, S)
    w = case[-1]
    r = np.ones(K1)  # the set-point the error is measured against
    block = kern.block_size(S)
    out, ys, us = run_linear(*case, r, 1.0, 100, block)
    y, u = linear_reference(*case)
    assert_traj(ys, y)
    assert_traj(us, u)
    assert_criteria(out, y, u, r, 1.0, 100)
    # the same criteria without storing trajectories
    out2, _, _ = run_linear(*case, r, 1.0, 100, block, store=False)
    np.testing.assert_array_equal(out2, out)
    assert w.shape[1] == M


def test_load_iae_and_usq_against_numpy_trapezoid():
    # IAE_LOAD: numpy's trapezoid of |r − y| from sample k_load on (r constant, so the held
    # set-point of the kernel's rule is r itself); USQ: numpy's trapezoid of u² over [0, T]
    rng = np.random.default_rng(3)
    case = linear_case(rng, 5, 3, 16)
    r = np.full(K1, 1.0)
    for k_load in (0, 100, 240, K1, 10 * K1):
        out, ys, us = run_linear(*case, r, 1.0, k_load, 16)
        for s in range(16):
            e = np.abs(r - ys[s])
            ref = np.trapezoid(e[k_load:], dx=DT) if k_load < K1 else 0.0
            assert abs(out[kern.IAE_LOAD, s] - ref) <= REL * e.max() * K1 * DT
            u2 = us[s] ** 2
            assert abs(out[kern.USQ, s] - np.trapezoid(u2, dx=DT)) <= REL * u2.max() * K1 * DT
        if k_load == 0:  # from the start: the whole IAE
            np.testing.assert_allclose(out[kern.IAE_LOAD], out[kern.IAE], rtol=REL)


def test_block_sizes_agree():
    # 32, 16, 4 and 1 lanes: the same operations per lane in the same order, so the same
    # numbers up to the vectorised code's contraction choices: each criterion within twice the
    # rounding tolerance `criteria` derives for it from the trajectories (REL, and for the
    # interpolated times the slope of z at the crossing, `_tol_time`)
    rng = np.random.default_rng(7)
    case = linear_case(rng, 3, 2, 7)
    r = np.ones(K1)
    runs = [run_linear(*case, r, 1.0, 50, b) for b in (1, 4, 16, kern.WIDE)]
    base, ys, us = runs[0]
    for o, _, _ in runs[1:]:
        for s in range(base.shape[1]):
            _, tol = criteria(ys[s], us[s], r, 1.0, 50)
            for name, row in ROWS.items():
                if np.isinf(base[row, s]):
                    assert o[row, s] == base[row, s], (name, s)
                else:
                    assert abs(o[row, s] - base[row, s]) <= 2 * tol[name], (name, s)


# ---------------------------------------------------------------- the sampled-data kernel


def sampled_reference(p, ctrl, w, r, noise, lim, aw, d, m):
    """The digital PID loop of `tuning._step.step_sampled`, one lane at a time in Python."""
    phi, gv, gw, cy, dyv, dyw, cu, duv, duw, cm, dmv, dmw = p
    N = phi.shape[0]
    S = ctrl.shape[1]
    K1_ = w.shape[0]
    low, high, dmax = lim
    y = np.empty((S, K1_))
    u = np.empty((S, K1_))
    for s in range(S):
        kp, ki, ad, bd, beta, kt = ctrl[:, s]
        x = np.zeros(N)
        integral = deriv = r_prev = ym_prev = c_prev = 0.0
        a_prev = 0.0
        held = []  # c_j, the controller's output held at sample j
        for k in range(K1_):
            ym = cm @ x + dmv * a_prev + dmw @ w[k] + noise[k]
            if k % m == 0:
                e = r[k] - ym
                deriv = ad * deriv + bd * (beta * (r[k] - r_prev) - (ym - ym_prev))
                v = kp * e + integral + deriv
                c = min(max(v, low), high)
                c = min(max(c, c_prev - dmax), c_prev + dmax)
                if aw == 0:
                    integral += ki * e
                elif aw == 1:
                    if not (c != v and ki * e * (v - c) > 0):
                        integral += ki * e
                else:
                    integral += ki * e + kt * (c - v)
                r_prev, ym_prev, c_prev = r[k], ym, c
            held.append(c_prev)
            a = held[k - d] if k >= d else 0.0
            y[s, k] = cy @ x + dyv * a + dyw @ w[k]
            u[s, k] = cu @ x + duv * a + duw @ w[k]
            x = phi @ x + gv * a + gw @ w[k]
            a_prev = a
    return y, u


def process_case(rng, N):
    """A random stable process, the same for every lane (as on the sampled-data path): the
    ZOH of a chain of N lags (DC gain 1 from a to y), in random coordinates so that every
    matrix is dense. Returns the kernel's process arguments, without a candidate axis."""
    tau = rng.uniform(0.3, 2.0, N)  # s
    A = np.diag(-1.0 / tau) + np.diag(1.0 / tau[1:], -1)  # x_i' = (x_{i-1} − x_i)/tau_i
    b = np.zeros(N)
    b[0] = 1.0 / tau[0]
    T = np.eye(N) + 0.3 * rng.standard_normal((N, N))
    Ti = np.linalg.inv(T)
    E = expm(np.block([[A, b[:, None]], [np.zeros((1, N + 1))]]) * DT)
    phi, gv = T @ E[:N, :N] @ Ti, T @ E[:N, N]
    cy = np.eye(N)[-1] @ Ti  # y = the last lag's state
    gw = 0.2 * rng.standard_normal((N, 2))
    cu = rng.standard_normal(N)
    cm = cy * (1.0 + 0.05 * rng.standard_normal())  # the sensor: y with a gain error
    dyv = 0.0
    duv = float(rng.uniform(0.5, 1.5))  # u feels the command at once
    dmv = float(0.01 * rng.standard_normal())
    dyw, duw, dmw = (0.1 * rng.standard_normal(2) for _ in range(3))
    arrays = [np.ascontiguousarray(a) for a in (phi, gv, gw, cy, dyw, cu, duw, cm, dmw)]
    phi, gv, gw, cy, dyw, cu, duw, cm, dmw = arrays
    return [phi, gv, gw, cy, dyv, dyw, cu, duv, duw, cm, dmv, dmw]


def pid_rows(rng, S, m):
    """Rows kp, ki, ad, bd, beta, kt of filtered PIDs sampled at h = m dt."""
    h = m * DT
    # well inside the stability margin of the lag chains of `process_case` (ultimate gain
    # >= 8, that of three equal lags), so the closed loops do not amplify rounding errors
    kc = rng.uniform(0.5, 2.0, S)
    ti = rng.uniform(1.5, 4.0, S)  # s
    td = rng.uniform(0.1, 0.5, S)  # s
    tf = td / 10  # s, derivative filter
    tt = np.sqrt(ti * td)  # s, tracking time
    ad = tf / (tf + h)
    bd = kc * td / (tf + h)
    beta = rng.uniform(0.0, 1.0, S)
    return np.ascontiguousarray(np.vstack([kc, kc * h / ti, ad, bd, beta, h / tt]))


def sampled_signals(rng, k_load=120, load=0.4, noise_std=0.01):
    w = np.zeros((K1, 2))
    w[:, 0] = 0.05 * np.sin(np.arange(K1) * 0.1)  # road
    w[k_load:, 1] = load  # load step
    r = np.ones(K1)
    r[:20] = 0.0  # the step at k = 20
    noise = noise_std * rng.standard_normal(K1)
    return w, r, noise


def run_sampled(p, ctrl, w, r, noise, lim, aw, d, m, k_load, block=16, norm=1.0):
    S = ctrl.shape[1]
    out = np.empty((kern.N_OUT, S))
    ys = np.empty((S, K1))
    us = np.empty((S, K1))
    ro = []
    for a in (w, r, noise):
        a = np.ascontiguousarray(a, dtype=float)
        a.flags.writeable = False
        ro.append(a)
    fn = kern.sampled(p[0].shape[0], block)
    fn(
        *p,
        ctrl,
        *ro,
        np.asarray(lim, dtype=float),
        np.int64(aw),
        np.int64(d),
        np.int64(m),
        DT,
        norm,
        BAND,
        np.int64(k_load),
        out,
        ys,
        us,
    )
    return out, ys, us


@pytest.mark.parametrize("aw", [0, 1, 2])
def test_sampled_kernel_matches_python_loop(aw):
    # limits that bind (the step asks for more than 1.6), a rate limit that binds, a delay of
    # d = 3 samples and a controller every m = 2 samples, noise on the measurement
    rng = np.random.default_rng(100 + aw)
    S = 19  # one full block of 16 lanes and a padded one
    p = process_case(rng, 3)
    ctrl = pid_rows(rng, S, 2)
    w, r, noise = sampled_signals(rng)
    lim = (-0.4, 1.6, 0.25)
    out, ys, us = run_sampled(p, ctrl, w, r, noise, lim, aw, 3, 2, 120)
    y, u = sampled_reference(p, ctrl, w, r, noise, lim, aw, 3, 2)
    assert_traj(ys, y)
    assert_traj(us, u)
    assert_criteria(out, y, u, r, 1.0, 120)
    # the limits did bind: the command reached both saturation and the rate limit
    cmd = command_trajectory(p, ctrl, w, r, noise, lim, aw, 3, 2)
    assert np.any(np.abs(cmd - lim[1]) <= REL * abs(lim[1]))  # the clip returns the limit
    assert np.any(np.isclose(np.abs(np.diff(cmd, axis=1)), lim[2], rtol=0, atol=REL))


def command_trajectory(p, ctrl, w, r, noise, lim, aw, d, m):
    """The applied command a_k of the reference loop: u − cu x − duw w is duv a."""
    phi, gv, gw, cy, dyv, dyw, cu, duv, duw, cm, dmv, dmw = p
    p2 = list(p)
    p2[7] = 1.0  # u = a
    p2[6] = np.zeros_like(cu)
    p2[8] = np.zeros_like(duw)
    _, a = sampled_reference(p2, ctrl, w, r, noise, lim, aw, d, m)
    return a


def test_anti_windup_modes_differ_when_saturated():
    # a check that the three modes are really three paths: with the limits binding, clamping
    # and back-calculation must each change the response relative to no anti-windup (by
    # tenths here; 1e-3 is 1e9 times the rounding REL, so only a real difference passes)
    rng = np.random.default_rng(5)
    p = process_case(rng, 3)
    ctrl = pid_rows(rng, 4, 2)
    w, r, noise = sampled_signals(rng)
    lim = (-0.4, 1.2, np.inf)
    ys = [run_sampled(p, ctrl, w, r, noise, lim, aw, 0, 2, 120)[1] for aw in (0, 1, 2)]
    assert np.max(np.abs(ys[1] - ys[0])) > 1e-3
    assert np.max(np.abs(ys[2] - ys[0])) > 1e-3


@pytest.mark.parametrize("d,m", [(0, 1), (3, 2), (1, 3)])
@pytest.mark.parametrize("low,dmax", [(0.0, np.inf), (0.3, np.inf), (0.3, 0.1)])
def test_open_loop_sampled_equals_linear(d, m, low, dmax):
    # kp = ki = bd = 0: v = 0, so the command is the clipped zero, max(0, low), reached at the
    # rate limit one controller sample at a time, held between samples and delayed by d
    # samples: an input known in advance. The linear kernel on the same phi with the command
    # column of gam = gv and that command as its first input column must give the same
    # numbers up to rounding (REL: the same products, summed in the same order).
    rng = np.random.default_rng(int(10 * low + d + 7 * m))
    S = 6
    p = process_case(rng, 4)
    phi, gv, gw, cy, dyv, dyw, cu, duv, duw, cm, dmv, dmw = p
    ctrl = pid_rows(rng, S, m)
    ctrl[[0, 1, 3]] = 0.0
    w, r, noise = sampled_signals(rng)
    out_s, ys_s, us_s = run_sampled(p, ctrl, w, r, noise, (low, 5.0, dmax), 2, d, m, 120)
    c = np.zeros(K1)  # the controller's held output
    prev = 0.0
    for k in range(K1):
        if k % m == 0:
            prev = min(max(low, prev - dmax), prev + dmax)
        c[k] = prev
    a = np.concatenate([np.zeros(d), c[: K1 - d]])
    wl = np.column_stack([a, w])

    def lanes(a):  # the linear kernel takes one system per lane: the same S times
        return np.ascontiguousarray(np.repeat(np.asarray(a, dtype=float)[..., None], S, -1))

    gam = np.concatenate([gv[:, None], gw], axis=1)
    dy = np.concatenate([[dyv], dyw])
    du = np.concatenate([[duv], duw])
    out_l, ys_l, us_l = run_linear(
        *(lanes(a) for a in (phi, gam, cy, dy, cu, du)), wl, r, 1.0, 120, 16
    )
    assert_traj(ys_s, ys_l)
    assert_traj(us_s, us_l)
    fin = np.isfinite(out_l)
    assert np.array_equal(fin, np.isfinite(out_s))
    scale = np.abs(out_l[fin]).max()
    assert np.max(np.abs(out_s[fin] - out_l[fin])) <= 1e3 * REL * scale


@pytest.mark.parametrize("S", [1, 4, 5, 31, 32, 33, 47, 48, 64, 100])
def test_spans_cover_the_batch_in_order(S):
    # every candidate in exactly one call, in order; wide blocks only where they are full
    got = kern.spans(S)
    assert [c for lo, hi, _ in got for c in range(lo, hi)] == list(range(S))
    for lo, hi, block in got:
        assert block in (1, 4, 16, kern.WIDE)
        assert block != kern.WIDE or (hi - lo) % kern.WIDE == 0
    if S < kern.WIDE:  # one call, as before wide blocks
        assert got == [(0, S, kern.block_size(S))]
    else:  # the wide blocks, then the rest (if any) in blocks of 16
        assert got[0] == (0, S - S % kern.WIDE, kern.WIDE)
        assert got[1:] == ([(S - S % kern.WIDE, S, 16)] if S % kern.WIDE else [])


def test_wide_and_narrow_blocks_give_the_same_batch():
    # simulate's split of a batch of 40 stable candidates (32 lanes, then 8 in a padded block
    # of 16) against the same candidates in blocks of 16 alone: the same numbers within the
    # rounding tolerance of `test_block_sizes_agree` (twice what `criteria` derives)
    rng = np.random.default_rng(11)
    S = 40
    case = linear_case(rng, 4, 2, S)
    r = np.ones(K1)
    base, ys, us = run_linear(*case, r, 1.0, 50, 16)
    phi, gam, cy, dy, cu, du, w = case
    parts = []
    for lo, hi, block in kern.spans(S):
        sl = slice(lo, hi)
        sub = [np.ascontiguousarray(a[..., sl]) for a in (phi, gam, cy, dy, cu, du)]
        parts.append(run_linear(*sub, w, r, 1.0, 50, block)[0])
    split = np.concatenate(parts, axis=1)
    for s in range(S):
        _, tol = criteria(ys[s], us[s], r, 1.0, 50)
        for name, row in ROWS.items():
            if np.isinf(base[row, s]):
                assert split[row, s] == base[row, s], (name, s)
            else:
                assert abs(split[row, s] - base[row, s]) <= 2 * tol[name], (name, s)


def test_variants_are_tagged(paper):
    found = kern.variants(paper.loop, tuned=paper.tuning.structure, extra=[("sampled", 5, 16)])
    assert found[0][0] == "modal" and found[0][3] == 2  # the paper's loops have modal forms
    assert found[-1] == ("sampled", 5, 16)
    assert kern._unspec(kern._spec(found[0])) == found[0]


def test_variants_of_the_sampled_path(paper):
    # with actuator limits the tuned PID and every PID of the config run on the sampled-data
    # path: its variants are the process's (plant 4 + actuator 1 + sensor 1 = 6 states, the
    # quarter car of eqs. 1–6 with the two lags), batches of 16 lanes and the final S = 1
    from tuning.config import load

    loop = load(PAPER, ["actuator.limits=[-5000.0,5000.0]"]).loop
    assert loop.process().A.shape[0] == 6
    ctl = [(c.controller, c.gains) for c in paper.controllers.values()]
    found = kern.variants(loop, ctl, tuned=paper.tuning.structure, batch=256)
    assert found == [("sampled", 6, 16), ("sampled", 6, 1)]
    # the linear loop keeps its linear variants (modal or dense), none sampled
    tuned = paper.tuning.structure
    assert all(v[0] in ("linear", "modal") for v in kern.variants(paper.loop, ctl, tuned=tuned))
