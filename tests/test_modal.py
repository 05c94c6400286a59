"""The modal form of `tuning.modal` and the modal variant of the linear kernel.

References: the balancing's scalings (powers of 2, so that the similarity is exact); SciPy's
``expm`` of the augmented matrix for the zero-order hold the modal form must reproduce; the
NumPy loop of `test_kernel` for the kernel's block stepping; and the dense path of
`tuning.simulation` for whole responses of the paper's loop.

Tolerances come from the conditioning of the modal transformation, κ₁ of the eigenvectors in
balanced coordinates (`tuning.modal.modal_basis`): a rounding error ε in the modal coordinates
reaches x (and y) amplified by at most κ₁, and it is carried from
step to step by Φ, whose spectral radius ρ < 1 bounds the sum of its powers by
``min(K, 1 / (1 − ρ))``; so the two forms' outputs may differ by
``8 ε (κ₁ + n) min(K, 1 / (1 − ρ)) max|y|`` (8: the products and sums of one step).
"""

import numpy as np
import pytest
from scipy.linalg import expm
from test_kernel import BAND, DT, K1, assert_criteria, assert_traj, linear_reference

import tuning.simulation as simulation
from tuning import _kernel as kern
from tuning.loop import Batch
from tuning.modal import KAPPA_MAX, modal_basis, modal_form, scales

from conftest import PAPER

EPS = np.finfo(float).eps


def _paper_batch(n_candidates, seed):
    """The closed loops of random PIDs (the random tuner's draws) of the paper's config."""
    from tuning.config import load
    from tuning.run import bounds_for

    cfg = load(PAPER)
    bounds = bounds_for(cfg.loop, cfg.tuning.bounds)
    K = bounds.from_unit(np.random.default_rng(seed).random((n_candidates, 3)))
    ((_, batch),) = simulation.batches(cfg.loop, cfg.tuning.structure, K)
    stable = ~simulation.unstable(batch.A)
    return cfg, K, batch.select_rows(stable)


def test_scales_balance_by_powers_of_two():
    rng = np.random.default_rng(1)
    S, n = 40, 6
    scale = 10.0 ** rng.uniform(-5, 5, (S, n))
    A = rng.standard_normal((S, n, n)) * scale[:, :, None] / scale[:, None, :]
    d = scales(A)
    mantissa, _ = np.frexp(d)
    assert np.all(mantissa == 0.5)  # powers of 2: D⁻¹ A D is exact
    Ab = A * d[:, None, :] / d[:, :, None]
    off = ~np.eye(n, dtype=bool)

    def spread(M):  # largest ratio of a state's row norm to its column norm, off the diagonal
        r = np.abs(np.where(off, M, 0)).sum(axis=2)
        c = np.abs(np.where(off, M, 0)).sum(axis=1)
        return np.max(np.maximum(r / c, c / r), axis=1)

    assert np.all(spread(Ab) < spread(A))
    assert np.all(spread(Ab) < 1e3) and np.median(spread(A)) > 1e4


def test_modal_form_is_the_zero_order_hold_of_the_paper_loops():
    # Φ_J and Γ_J step the same system as SciPy's expm of the augmented matrix: their step
    # responses (y and u to each input) agree over 2,000 steps within the bound of the
    # module docstring, per candidate
    cfg, _, batch = _paper_batch(200, seed=4)
    dt = cfg.scenario("1").dt
    form = modal_form(batch, dt)
    assert form.ok.mean() > 0.99  # the paper's loops are well-conditioned (KAPPA_MAX)
    assert np.all(form.kappa[form.ok] <= KAPPA_MAX)
    sel = np.flatnonzero(form.ok)[:40]
    n, m = batch.B.shape[1:]
    steps = 2000
    for s in sel:
        M = np.zeros((n + m, n + m))
        M[:n, :n], M[:n, n:] = batch.A[s] * dt, batch.B[s] * dt
        E = expm(M)
        phi, gam = E[:n, :n], E[:n, n:]
        j = int(np.flatnonzero(form.ok[: s + 1]).size - 1)  # column of s in the form
        blocks = np.zeros((n, n))
        for b in range(n // 2):
            blocks[2 * b : 2 * b + 2, 2 * b : 2 * b + 2] = form.phi[
                4 * b : 4 * b + 4, 0, j
            ].reshape(2, 2)
        if n % 2:
            blocks[-1, -1] = form.phi[-1, 0, j]
        x = np.zeros((n, m))
        z = np.zeros((n, m))
        ref, got = [], []
        for _ in range(steps):
            x = phi @ x + gam
            z = blocks @ z + form.gam[:, :, j]
            ref.append(np.concatenate([batch.Cy[s] @ x, batch.Cu[s] @ x]))
            got.append(np.concatenate([form.cy[:, j] @ z, form.cu[:, j] @ z]))
        ref, got = np.array(ref), np.array(got)
        rho = np.max(np.abs(np.linalg.eigvals(phi)))
        bound = 8 * EPS * (form.kappa[s] + n) * min(steps, 1 / (1 - rho)) * np.abs(ref).max(axis=0)
        assert np.all(np.abs(got - ref).max(axis=0) <= bound), (s, form.kappa[s])


def test_modal_kernel_steps_its_blocks_as_the_numpy_loop():
    # the modal variant on a block-diagonal form against the dense NumPy reference of the
    # same system (the blocks written out as a matrix): trajectories and every criterion
    # within `test_kernel`'s rounding tolerances
    rng = np.random.default_rng(12)
    for n in (4, 5):
        S, M = 9, 2
        nb, nc = n // 2, 4 * (n // 2) + n % 2
        coef = np.zeros((nc, 1, S))
        dense = np.zeros((n, n, S))
        for s in range(S):
            for b in range(nb):
                if b % 2 == 0:  # a complex pair: rotation and contraction
                    rad, ang = rng.uniform(0.6, 0.93), rng.uniform(0.05, 0.6)
                    blk = rad * np.array([[np.cos(ang), np.sin(ang)], [-np.sin(ang), np.cos(ang)]])
                else:  # two real eigenvalues
                    blk = np.diag(rng.uniform(0.5, 0.93, 2))
                coef[4 * b : 4 * b + 4, 0, s] = blk.ravel()
                dense[2 * b : 2 * b + 2, 2 * b : 2 * b + 2, s] = blk
            if n % 2:
                coef[-1, 0, s] = dense[-1, -1, s] = rng.uniform(0.5, 0.93)
        gam = rng.standard_normal((n, M, S)) * 0.2
        cy, cu = rng.standard_normal((n, S)), rng.standard_normal((n, S))
        dy, du = rng.standard_normal((M, S)) * 0.1, rng.standard_normal((M, S))
        w = np.zeros((K1, M))
        w[:, 0] = 1.0
        w[:, 1] = 0.05 * rng.standard_normal(K1)
        r = np.ones(K1)
        wr, rr = w.copy(), r.copy()
        wr.flags.writeable = rr.flags.writeable = False
        out = np.empty((kern.N_OUT, S))
        ys, us = np.empty((S, K1)), np.empty((S, K1))
        kern.kernel(n, 16, M, modal=True)(
            coef, gam, cy, dy, cu, du, wr, rr, DT, 1.0, BAND, np.int64(100), out, ys, us
        )
        y, u = linear_reference(dense, gam, cy, dy, cu, du, w)
        assert_traj(ys, y)
        assert_traj(us, u)
        assert_criteria(out, y, u, r, 1.0, 100)


def _responses(cfg, K, scenario):
    return simulation.simulate(
        cfg.loop, cfg.scenario(scenario), cfg.tuning.structure, K, trajectories=True
    )


@pytest.mark.parametrize("scenario", ["1", "2"])
def test_simulate_modal_and_dense_paths_agree(scenario, monkeypatch):
    # the paper's scenarios (30,001 samples), 48 random PIDs: the two paths' trajectories
    # within the bound of the module docstring, and their ISE within what that difference
    # of y allows (|Δ∫e²| <= ∫ 2|e||Δy| + Δy², over the horizon T)
    from tuning.config import load
    from tuning.run import bounds_for

    cfg = load(PAPER)
    bounds = bounds_for(cfg.loop, cfg.tuning.bounds)
    K = bounds.from_unit(np.random.default_rng(8).random((48, 3)))
    modal = _responses(cfg, K, scenario)
    with monkeypatch.context() as mp:
        mp.setattr(
            simulation,
            "modal_form",
            lambda b, dt: modal_form(b, dt)._replace(ok=np.zeros(b.size, dtype=bool)),
        )
        dense = _responses(cfg, K, scenario)
    np.testing.assert_array_equal(modal.stable, dense.stable)
    ((_, batch),) = simulation.batches(cfg.loop, cfg.tuning.structure, K)
    st = np.flatnonzero(modal.stable)
    form = modal_form(batch.select_rows(st), cfg.scenario(scenario).dt)
    T = modal.t[-1]
    for g, s in enumerate(st):
        n = batch.A.shape[1]
        lam = np.linalg.eigvals(batch.A[s])
        rho = np.exp(np.max(lam.real) * cfg.scenario(scenario).dt)
        steps = modal.y.shape[1]
        kappa = form.kappa[g]
        assert np.isfinite(kappa)
        dy = np.abs(modal.y[s] - dense.y[s]).max()
        bound = 8 * EPS * (kappa + n) * min(steps, 1 / (1 - rho)) * np.abs(dense.y[s]).max()
        assert dy <= bound, (s, dy, bound)
        e = np.abs(dense.r - dense.y[s]).max()
        assert abs(modal["ise"][s] - dense["ise"][s]) <= (2 * e * bound + bound**2) * T


def test_an_ill_conditioned_loop_takes_the_dense_form():
    # a nearly defective eigenvalue (a Jordan block split by 1e-10): κ₁ of its eigenvectors
    # ~ 1e10, over the limit, so no modal form (and no κ reported: inf); the same system with
    # the eigenvalues apart has one
    def batch(a22):
        A = np.array([[[-1.0, 1.0, 0.0], [0.0, a22, 1.0], [0.0, 0.0, -2.0]]])
        return Batch(
            A,
            np.ones((1, 3, 2)),
            np.ones((1, 3)),
            np.zeros((1, 2)),
            np.ones((1, 3)),
            np.zeros((1, 2)),
        )

    near = modal_form(batch(-1.0 - 1e-10), 0.01)
    assert not near.ok[0] and np.isinf(near.kappa[0])
    assert modal_basis(batch(-1.0 - 1e-10).A, np.inf)[5][0] > 1e8  # refused for its κ₁
    apart = modal_form(batch(-1.5), 0.01)
    assert apart.ok[0] and apart.kappa[0] < 1e2
