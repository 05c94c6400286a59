"""tuning.covariance against closed forms, scipy, a stochastic simulation, the kernel and
python-control."""

from dataclasses import replace

import control as ct
import numpy as np
import pytest
from scipy.integrate import simpson
from scipy.linalg import expm, solve_continuous_lyapunov

from tuning.controllers import PID
from tuning.covariance import quadratic_criteria, rms, stationary_covariance
from tuning.errors import ConfigError
from tuning.loop import Loop
from tuning.scenario import Noise, Scenario
from tuning.signals import PiecewiseConstant, constant
from tuning.simulation import batches, simulate

EPS = np.finfo(float).eps

# Table 3's PIDs (one structure group: integral and derivative on)
TABLE3_PIDS = np.array([[118200, 14.27, 0.357], [19461, 40.0, 7.39], [197000, 62.8, 0.453]])


def oscillator(zeta, omega):
    """ẍ + 2ζω ẋ + ω² x = ξ as dx/dt = A x + G ξ, x = [position, velocity]."""
    A = np.array([[0.0, 1.0], [-omega * omega, -2.0 * zeta * omega]])
    return A, np.array([[0.0], [1.0]])


def test_first_order_variance_closed_form():
    # dx = −a x dt + dβ: var = q / (2a), closed form; rounding of two operations (4 eps)
    a = np.array([0.1, 1.0, 30.0])
    q = 0.7
    P = stationary_covariance(-a[:, None, None], np.ones((1, 1)), [q])
    assert P[:, 0, 0] == pytest.approx(q / (2 * a), rel=4 * EPS)


@pytest.mark.parametrize("method", ["eig", "schur"])
def test_oscillator_position_variance_closed_form(method):
    # ẍ + 2ζω ẋ + ω² x = ξ: var(x) = q / (4 ζ ω³), var(ẋ) = q / (4 ζ ω) (closed form).
    # Tolerance: n·eps·κ with κ = ‖A‖²/(2ζω)² bounding the condition of the Lyapunov
    # operator of this 2x2 system (its smallest eigenvalue 2 Re λ = −2ζω)
    q = 2.0
    for zeta, omega in ((0.05, 3.0), (0.7, 0.5), (1.5, 10.0)):
        A, G = oscillator(zeta, omega)
        P = stationary_covariance(A[None], G, [q], method=method)[0]
        kappa = np.linalg.norm(A) ** 2 / (2 * zeta * omega) ** 2
        tol = 2 * EPS * kappa
        assert P[0, 0] == pytest.approx(q / (4 * zeta * omega**3), rel=tol)
        assert P[1, 1] == pytest.approx(q / (4 * zeta * omega), rel=tol)
        assert rms(P[None], np.array([[1.0, 0.0]]))[0, 0] == pytest.approx(
            np.sqrt(q / (4 * zeta * omega**3)), rel=tol
        )


def random_stable(rng, S, n, k):
    A = rng.standard_normal((S, n, n))
    shift = np.max(np.linalg.eigvals(A).real, axis=1) + rng.uniform(0.1, 2.0, S)
    A -= shift[:, None, None] * np.eye(n)
    return A, rng.standard_normal((S, n, k))


@pytest.mark.parametrize("method", ["eig", "schur"])
def test_random_batches_against_scipy(method):
    # reference: scipy.linalg.solve_continuous_lyapunov candidate by candidate. Both are
    # backward stable to O(n eps) relative residual, so they agree within n·eps·κ_L, where
    # κ_L = ‖(I⊗A + A⊗I)⁻¹‖₂ ‖I⊗A + A⊗I‖₂ is the Lyapunov operator's condition (computed)
    rng = np.random.default_rng(12)
    S, n, k = 20, 6, 2
    A, G = random_stable(rng, S, n, k)
    q = np.array([[1.0, 0.3], [0.3, 0.5]])
    P = stationary_covariance(A, G, q, method=method)
    eye = np.eye(n)
    for s in range(S):
        ref = solve_continuous_lyapunov(A[s], -G[s] @ q @ G[s].T)
        L = np.kron(eye, A[s]) + np.kron(A[s], eye)
        kappa = np.linalg.cond(L)
        assert np.max(np.abs(P[s] - ref)) <= n * EPS * kappa * np.max(np.abs(ref))


def test_variance_against_stochastic_simulation():
    # the exact zero-order-hold discretisation of the same SDE, x_{k+1} = Φ x_k + v_k with
    # v_k ~ N(0, Qd), Qd = ∫₀ʰ e^{Aτ} G q Gᵀ e^{Aᵀτ} dτ from Van Loan's block exponential,
    # started from the stationary law and stepped M chains × L samples. The estimate of
    # var(x₁) is a mean of x₁²; for a Gaussian process Cov(x_i², x_j²) = 2 C(i − j)², so its
    # standard deviation is sqrt(2 Σ_ij C(i − j)² / M) / L with the autocovariance
    # C(k) = [Φ^k P]₁₁ (the effective number of samples of the correlated chain): 5 sigma
    zeta, omega, q, h = 0.2, 2.0, 3.0, 0.05
    A, G = oscillator(zeta, omega)
    P = stationary_covariance(A[None], G, [q])[0]
    n = 2
    V = np.zeros((2 * n, 2 * n))
    V[:n, :n] = -A * h
    V[:n, n:] = G @ G.T * q * h
    V[n:, n:] = A.T * h
    E = expm(V)
    phi = E[n:, n:].T
    Qd = phi @ E[:n, n:]
    rng = np.random.default_rng(2024)
    M, L = 2000, 1000
    x = rng.standard_normal((M, n)) @ np.linalg.cholesky(P).T
    chol = np.linalg.cholesky(0.5 * (Qd + Qd.T))
    acc = 0.0
    for _ in range(L):
        acc += np.sum(x[:, 0] ** 2)
        x = x @ phi.T + rng.standard_normal((M, n)) @ chol.T
    est = acc / (M * L)
    C = np.empty(L)
    Pk = P.copy()
    for k in range(L):
        C[k] = Pk[0, 0]
        Pk = phi @ Pk
    lags = np.arange(L)
    weights = np.where(lags == 0, L, 2 * (L - lags))  # pairs (i, j) with |i − j| = k
    sigma = np.sqrt(2 * np.sum(weights * C**2) / M) / L
    assert abs(est - P[0, 0]) <= 5 * sigma


def test_unstable_and_marginal_covariance_are_inf():
    # an unstable and an undamped oscillator have no stationary covariance: inf, never NaN
    A = np.stack([oscillator(-0.1, 1.0)[0], oscillator(0.0, 1.0)[0], oscillator(0.5, 1.0)[0]])
    P = stationary_covariance(A, np.array([[0.0], [1.0]]), [1.0])
    assert np.all(np.isinf(P[:2])) and np.all(np.isfinite(P[2]))
    out = rms(P, np.array([[1.0, 0.0]]))
    assert np.isinf(out[0, 0]) and np.isinf(out[1, 0]) and np.isfinite(out[2, 0])


def test_bad_shapes_are_config_errors():
    A = oscillator(0.5, 1.0)[0][None]
    with pytest.raises(ConfigError, match="q must be"):
        stationary_covariance(A, np.ones((2, 1)), [1.0, 2.0])
    with pytest.raises(ConfigError, match="semi-definite"):
        stationary_covariance(A, np.ones((2, 1)), [-1.0])


def euler_maclaurin_itse(batch, r0, w0, T, e_T, de_T):
    """The h² and h⁴ coefficients a, b of the trapezoid error of ∫₀ᵀ t e² dt, g = t e².

    Euler–Maclaurin: T_h − I = (h²/12) [g′]₀ᵀ − (h⁴/720) [g‴]₀ᵀ + O(h⁶), with g′ = e² + 2 t e ė
    and, from rest with Dy = 0 (x(0) = 0, w constant), e(0) = r0, ė(0) = −Cy B w0, ë(0) =
    −Cy A B w0, so g‴(0) = 6 ė(0)² + 6 e(0) ë(0). At T the loop has settled (g‴(T) ≈ 0,
    below the rounding); g′(T) from the kernel's end samples.
    """
    Bw = batch.B @ w0
    e1 = -np.einsum("sn,sn->s", batch.Cy, Bw)
    e2 = -np.einsum("sn,snm,sm->s", batch.Cy, batch.A, Bw)
    a = ((e_T**2 + 2 * T * e_T * de_T) - r0**2) / 12
    b = (6 * e1**2 + 6 * r0 * e2) / 720
    return a, b


def test_exact_criteria_are_the_limit_of_the_kernels_trapezoid(paper):
    # reference: the kernel's trapezoid ISE/ITSE (tuning.simulation.simulate) on the paper's
    # loop and scenario 1 at h = 5 ms and 10 ms; its states are exact at the samples (ZOH of
    # a constant input), so the difference is the trapezoid rule's error
    loop, sc = paper.loop, paper.scenario("1")
    ((idx, batch),) = batches(loop, PID(), TABLE3_PIDS)
    exact = quadratic_criteria(batch, sc)
    T, r0 = sc.horizon, 0.05
    d, resp, rounds = {}, {}, {}
    for h in (0.005, 0.01):
        resp[h] = simulate(loop, replace(sc, dt=h), PID(), TABLE3_PIDS, trajectories=True)
        d[h] = {k: resp[h][k] - exact[k] for k in ("ise", "itse")}
        # rounding of the kernel: K sequential sums and the states' propagation, ≤ K·n·eps
        # relative (K steps, n states)
        K, n = sc.horizon / h, batch.A.shape[1]
        rounding = rounds[h] = {k: K * n * EPS * exact[k] for k in ("ise", "itse")}
        # the trapezoid rule's bound |T_h − I| ≤ (T/12) h² max|f″|, f = e² and t e²; f″ from
        # the second differences of the samples (each one a value of f″, mean-value theorem)
        e = r0 - resp[h].y  # the set-point is r0 throughout
        t = replace(sc, dt=h).time()
        for key, f in (("ise", e**2), ("itse", t * e**2)):
            f2 = np.max(np.abs(np.diff(f, 2, axis=1)), axis=1) / h**2
            assert np.all(np.abs(d[h][key]) <= T / 12 * h**2 * f2 + rounding[key])
    # ITSE: the error is a h² + b h⁴ + O(h⁶) with a, b computed (euler_maclaurin_itse); the
    # ratio of the errors at 2h and h is 4 (1 + 4 β h²) / (1 + β h²), β = b / a, to O(h⁴):
    # asserted within the size of its h² correction (the asymptotic regime), plus what the
    # rounding of the two differences (≤ rounds[h] each) moves their ratio by
    y = resp[0.005].y
    e_T, de_T = r0 - y[:, -1], -(y[:, -1] - y[:, -2]) / 0.005
    a, b = euler_maclaurin_itse(batch, r0, np.array([r0, 0, 0, 0]), T, e_T, de_T)
    h = 0.005
    beta = b / a
    predicted = 4 * (1 + 4 * beta * h * h) / (1 + beta * h * h)
    ratio = d[0.01]["itse"] / d[0.005]["itse"]
    moved = np.abs(ratio) * sum(rounds[h]["itse"] / np.abs(d[h]["itse"]) for h in (0.005, 0.01))
    assert np.all(np.abs(ratio - predicted) <= np.abs(predicted - 4) + moved)
    assert np.all(
        np.abs(d[0.005]["itse"] - (a * h**2 + b * h**4))
        <= np.max(np.abs(beta * h * h)) * np.abs(a * h**2 + b * h**4) + rounds[0.005]["itse"]
    )
    # ISE: f′(0) = 2 e ė = 0 and f′(T) ≈ 0 here, so the h² term vanishes and the error
    # shrinks as h⁴ (faster than h²): f‴(0) = 2 e(0) e‴(0), e‴(0) = −Cy A² B w0, the h⁴
    # coefficient −(f‴(T) − f‴(0))/720; asserted within its own size and the ratio ≥ 4
    Bw = batch.B @ np.array([r0, 0, 0, 0])
    e3 = -np.einsum("sn,snm,smk,sk->s", batch.Cy, batch.A, batch.A, Bw)
    b_ise = 2 * r0 * e3 / 720
    assert np.all(d[0.01]["ise"] / d[0.005]["ise"] >= 4)
    assert np.all(np.abs(d[0.005]["ise"] - b_ise * h**4) <= np.abs(b_ise * h**4))


def test_against_python_control_and_simpson():
    # reference: python-control's forced_response of 1/(s+1)³ under a PI (Kc = 1, τI = 2 s),
    # a unit step on a 1 ms grid, integrated by Simpson's rule. Its error ≤ (T/180) h⁴
    # max|f⁗|, f⁗ from the fourth differences of the samples; plus rounding N·eps·value
    plant = ct.tf([1.0], [1.0, 3.0, 3.0, 1.0])
    loop = Loop(plant)
    K = np.array([[1.0, 2.0, 0.0]])
    T, h = 40.0, 1e-3
    sc = Scenario("step", T, 0.01, setpoint=constant(1.0))
    ((idx, batch),) = batches(loop, PID(), K)
    exact = quadratic_criteria(batch, sc)
    C = ct.tf([1.0, 0.5], [1.0, 0.0])  # Kc (1 + 1/(τI s)) = (s + 0.5)/s
    t = np.linspace(0.0, T, int(round(T / h)) + 1)
    y = ct.forced_response(ct.feedback(C * plant, 1), t, np.ones_like(t)).outputs
    e = 1.0 - y
    for key, f in (("ise", e**2), ("itse", t * e**2)):
        ref = simpson(f, x=t)
        f4 = np.max(np.abs(np.diff(f, 4))) / h**4
        tol = T / 180 * h**4 * f4 + t.size * EPS * abs(ref)
        assert abs(exact[key][0] - ref) <= tol


def test_unstable_candidate_is_inf_and_noise_is_refused(paper):
    # Ku = 8 for 1/(s+1)³: a P gain of 20 is unstable (Routh), 2 stable
    loop = Loop(ct.tf([1.0], [1.0, 3.0, 3.0, 1.0]))
    sc = Scenario("step", 30.0, 0.01, setpoint=constant(1.0))
    ((idx, batch),) = batches(loop, PID(), np.array([[20.0, np.inf, 0.0], [2.0, np.inf, 0.0]]))
    out = quadratic_criteria(batch, sc)
    assert np.isinf(out["ise"][0]) and np.isinf(out["itse"][0])
    assert np.all(np.isfinite([out["ise"][1], out["itse"][1]]))
    noisy = replace(sc, noise=Noise(0.01, seed=1))
    with pytest.raises(ConfigError, match="measurement noise") as err:
        quadratic_criteria(batch, noisy)
    assert "\n" not in str(err.value)


def test_van_loan_path_agrees_with_the_lyapunov_path(paper):
    # two derivations of the same integrals (module doc): the equilibrium/Lyapunov form the
    # stable candidates take and Van Loan's block exponential the marginal ones take, on the
    # paper's loop with scenario 2's random road (many segments). Tolerance: rounding of the
    # ~40 segments' exponentials and doublings, K_d·n·eps·κ with κ = cond(A) of the balanced
    # batch, K_d = segments × (doublings + 1)
    from tuning.covariance import _balance, _segments, _van_loan_criteria

    sc = paper.scenario("2")
    ((idx, batch),) = batches(paper.loop, PID(), TABLE3_PIDS)
    exact = quadratic_criteria(batch, sc)
    starts, lengths, w = _segments(sc)
    d = _balance(batch.A)
    A = batch.A * d[:, None, :] / d[:, :, None]
    sub = type(batch)(A, batch.B / d[:, :, None], batch.Cy * d, batch.Dy, batch.Cu * d, batch.Du)
    ise, itse = _van_loan_criteria(sub, starts, lengths, w, np.array([1.0, 0.0, 0.0, 0.0]))
    norm = np.max(np.abs(A).sum(axis=1))
    doublings = np.ceil(np.log2(np.maximum(norm * lengths.max(), 1.0)))
    kappa = np.linalg.cond(A)
    tol = lengths.size * (doublings + 1) * A.shape[1] * EPS * kappa
    assert np.all(np.abs(ise - exact["ise"]) <= tol * exact["ise"])
    assert np.all(np.abs(itse - exact["itse"]) <= tol * exact["itse"])


def kappas(batch):
    """κ₁(V) of the modal path's eigenvectors and κ₂ of the balanced A, per candidate.

    V: the eigenvectors, columns of unit 2-norm, of A in the modal path's balanced coordinates
    (`tuning.modal.scales`); Ã = D⁻¹ A D balanced by `_balance`, the basis of the Lyapunov/expm
    path.
    """
    from tuning.covariance import _balance
    from tuning.modal import scales

    d = scales(batch.A, start=scales(np.abs(batch.A).mean(axis=0, keepdims=True)))
    _, V = np.linalg.eig(batch.A * d[:, None, :] / d[:, :, None])
    V = V / np.linalg.norm(V, axis=1)[:, None, :]
    Vi = np.linalg.inv(V)
    k1 = np.abs(V).sum(axis=1).max(axis=1) * np.abs(Vi).sum(axis=1).max(axis=1)
    d = _balance(batch.A)
    return k1, np.linalg.cond(batch.A * d[:, None, :] / d[:, :, None])


# Table 3's PIDs and one whose loop has three real modes (the others have one), so that
# both shapes of the spectrum (3 and 2 conjugate pairs) are in the batch
MODAL_PIDS = np.vstack([TABLE3_PIDS, [[15000.0, 50.0, 6.5]]])


@pytest.mark.parametrize("name", ["1", "2"])
def test_modal_path_agrees_with_the_lyapunov_expm_path(paper, name):
    # the same integrals two ways (module doc): one eigendecomposition per candidate (the
    # modal path) against the equilibrium, two Lyapunov solutions and one expm per distinct
    # segment length (modal=False), on the paper's loop, scenario 1 (one segment) and 2 (its
    # random road, 36 segments). Rounding bound: each path computes its per-segment terms
    # (ε²h, 2ε g(d' − d), dᵀP₀d, d'ᵀP₀d' and their ITSE kin) to n·eps times the condition of
    # the basis it works in, κ₁(V) of the eigenvectors for the modal path and κ₂(Ã) of the
    # balanced A for the other (as in the Van Loan test), and then adds 5 terms a segment
    # over J segments (5J·eps): the two agree within (n + 5J)·eps·(κ₁(V) + κ₂(Ã)) relative
    # (the terms of a segment do not cancel much: ISE and ITSE add non-negative integrals)
    from tuning.covariance import MODAL_RTOL, _segments
    from tuning.modal import modal_basis

    sc = paper.scenario(name)
    ((idx, batch),) = batches(paper.loop, PID(), MODAL_PIDS)
    n = batch.A.shape[1]
    lam = np.linalg.eigvals(batch.A)
    assert set(np.sum(lam.imag > 0, axis=1)) == {2, 3}  # the premise: both spectra
    take = modal_basis(batch.A, MODAL_RTOL)[0]
    assert take.tolist() == list(range(len(MODAL_PIDS)))  # all of them take the modal path
    fast = quadratic_criteria(batch, sc)
    ref = quadratic_criteria(batch, sc, modal=False)
    k1, kA = kappas(batch)
    assert np.all(n * EPS * k1 <= MODAL_RTOL)
    J = _segments(sc)[0].size
    for key in ("ise", "itse"):
        tol = (n + 5 * J) * EPS * (k1 + kA) * np.abs(ref[key])
        assert np.all(np.abs(fast[key] - ref[key]) <= tol)


def test_modal_path_on_random_batches_agrees_with_the_lyapunov_expm_path():
    # random stable systems of several orders (real and complex modes in every mix), four
    # inputs held over a few segments (J = 4) of a set-point and a road; the same rounding
    # bound as above. Only the candidates the modal path takes are compared: the others go
    # the same way with modal=False, and are equal
    from tuning.covariance import MODAL_RTOL, _segments
    from tuning.loop import Batch
    from tuning.modal import modal_basis

    rng = np.random.default_rng(7)
    sc = Scenario(
        "steps",
        20.0,
        0.01,
        setpoint=PiecewiseConstant(np.array([0.0, 3.0]), np.array([1.0, -0.5])),
        road=PiecewiseConstant(np.array([0.0, 1.5, 7.25]), np.array([0.0, 0.2, -0.1])),
    )
    for n in (1, 3, 6):
        S = 40
        A, _ = random_stable(rng, S, n, 1)
        batch = Batch(
            A,
            rng.standard_normal((S, n, 4)),
            rng.standard_normal((S, n)),
            rng.standard_normal((S, 4)),
            rng.standard_normal((S, n)),
            rng.standard_normal((S, 4)),
        )
        take = modal_basis(A, MODAL_RTOL)[0]
        assert take.size >= S // 2
        fast = quadratic_criteria(batch, sc)
        ref = quadratic_criteria(batch, sc, modal=False)
        k1, kA = kappas(batch)
        rest = np.setdiff1d(np.arange(S), take)
        J = _segments(sc)[0].size
        for key in ("ise", "itse"):
            tol = (n + 5 * J) * EPS * (k1 + kA) * np.abs(ref[key])
            assert np.all(np.abs(fast[key] - ref[key])[take] <= tol[take])
            assert np.array_equal(fast[key][rest], ref[key][rest])


def test_ill_conditioned_and_marginal_candidates_do_not_take_the_modal_path():
    # a nearly defective A (a Jordan block split by 1e-9: κ(V) ~ 1e9, n·eps·κ ≫ MODAL_RTOL)
    # and an undamped mode (no decay) fall back, an unstable one is +inf, a well-conditioned
    # one takes the modal path. The results of the others are those of modal=False (equal)
    from tuning.covariance import MODAL_RTOL
    from tuning.loop import Batch
    from tuning.modal import modal_basis

    A = np.stack(
        [
            [[-1.0, 1.0], [0.0, -1.0 - 1e-9]],
            oscillator(0.0, 1.0)[0],
            oscillator(-0.1, 1.0)[0],
            oscillator(0.5, 1.0)[0],
        ]
    )
    S = A.shape[0]
    B = np.zeros((S, 2, 4))
    B[:, 1, 0] = 1.0
    batch = Batch(
        A, B, np.tile([1.0, 0.0], (S, 1)), np.zeros((S, 4)), np.zeros((S, 2)), np.zeros((S, 4))
    )
    basis = modal_basis(A, MODAL_RTOL)
    assert basis[0].tolist() == [3]  # the modal path
    assert basis[6].tolist() == [2]  # +inf at once: Re λ = 0.1 is far beyond its rounding
    sc = Scenario("step", 30.0, 0.01, setpoint=constant(1.0))
    fast = quadratic_criteria(batch, sc)
    ref = quadratic_criteria(batch, sc, modal=False)
    for key in ("ise", "itse"):
        assert np.array_equal(fast[key][:3], ref[key][:3])
        assert np.isfinite(fast[key][0]) and np.isinf(fast[key][2])


def test_a_tuning_run_with_exact_integrals_scores_by_the_closed_form(paper):
    # [tuning] integrals = "exact": the Problem's costs are quadratic_criteria's (the same
    # computation: equal), and within the trapezoid rule's error of the simulator's (as in
    # test_exact_criteria_are_the_limit_of_the_kernels_trapezoid: ≤ (T/12) h² max|f″|; here
    # 1e-5 relative bounds it at h = 0.01 s for these Table 3 PIDs)
    from tuning.config import build
    from tuning.run import problem_from_config

    data = dict(paper.data)
    data["tuning"] = dict(data.get("tuning", {}), integrals="exact")
    cfg = build(data)
    exact = problem_from_config(cfg, scenario="1", objective="ise", budget=100, jobs=1)
    samples = problem_from_config(paper, scenario="1", objective="ise", budget=100, jobs=1)
    assert exact._closed_form and not samples._closed_form
    ((_, batch),) = batches(paper.loop, cfg.tuning.structure, TABLE3_PIDS)
    c = exact.evaluate(TABLE3_PIDS)
    assert np.array_equal(c, quadratic_criteria(batch, paper.scenario("1"))["ise"])
    assert c == pytest.approx(samples.evaluate(TABLE3_PIDS), rel=1e-5)


@pytest.mark.parametrize(
    "change, words",
    [
        ({"objective": "iae"}, "it reads iae"),
        ({"objective": ["ise", "max_force"]}, "it reads max_force"),
    ],
)
def test_exact_integrals_refuse_what_they_cannot_compute(paper, change, words):
    from tuning.config import build
    from tuning.run import problem_from_config

    data = dict(paper.data)
    data["tuning"] = dict(data.get("tuning", {}), integrals="exact", **change)
    with pytest.raises(ConfigError, match=words):
        problem_from_config(build(data), scenario="1", budget=10, jobs=1)
    limited = dict(data, actuator=dict(data.get("actuator", {}), limits=[-5e3, 5e3]))
    limited["tuning"] = dict(data["tuning"], objective="ise")
    with pytest.raises(ConfigError, match="limits or dead time"):
        problem_from_config(build(limited), scenario="1", budget=10, jobs=1)


def test_phasors_through_the_half_angle_tangent_against_exp():
    # reference: numpy's complex exp, within 1 ulp a part. _phasors' own bound is 5 eps
    # |scale| a part (its docstring: the tangent's ulp moves the angle by eps, then 7 and 4
    # roundings of eps/2): together within 6 eps |scale|. Angles up to 1e6 rad, near the
    # tangent's poles (θ/2 an odd multiple of π/2, where t is huge) and near 0
    from tuning.covariance import _phasors

    rng = np.random.default_rng(3)
    k = np.arange(1, 400)
    theta = np.concatenate(
        [
            rng.uniform(-1e6, 1e6, 4000),
            rng.uniform(-10.0, 10.0, 4000),
            (2 * k + 1) * np.pi,
            np.nextafter((2 * k + 1) * np.pi, 0.0),
            [0.0, 1e-300, -1e-12],
        ]
    )
    scale = 10.0 ** rng.uniform(-30, 3, theta.size)
    ref = scale * np.exp(1j * theta)
    out = np.empty(theta.size, complex)
    _phasors(theta.copy(), scale.copy(), np.empty((2, theta.size)), out)
    assert np.all(np.abs(out.real - ref.real) <= 6 * EPS * scale)
    assert np.all(np.abs(out.imag - ref.imag) <= 6 * EPS * scale)


@pytest.mark.parametrize("name", ["1", "2"])
def test_modal_sums_do_not_depend_on_the_order_of_the_modes(paper, name):
    # the same basis with its modes reversed: a conjugate pair then comes with Im λ < 0 first,
    # not LAPACK's order, so `_lanes` propagates every mode itself (with exp, not the
    # partners' conjugates); the two orders compute the same sums. Each is within the modal
    # path's rounding bound of the previous test, (n + 5J)·eps·κ₁(V) relative, of the exact
    # value (κ₁ does not change with the order): they agree within twice that
    from tuning.covariance import MODAL_RTOL, _lanes, _modal_criteria, _segments
    from tuning.modal import modal_basis

    sc = paper.scenario(name)
    ((idx, batch),) = batches(paper.loop, PID(), MODAL_PIDS)
    take, lam, V, W, d, kappa, _ = modal_basis(batch.A, MODAL_RTOL)
    assert take.size == len(MODAL_PIDS)
    starts, lengths, w = _segments(sc)
    rcol = np.array([1.0, 0.0, 0.0, 0.0])
    rev = slice(None, None, -1)
    assert _lanes(lam)[2] > 0 and _lanes(lam[:, rev])[2] == 0  # the premise: both layouts
    fast = _modal_criteria(batch, (lam, V, W, d), starts, lengths, w, rcol)
    other = _modal_criteria(
        batch, (lam[:, rev], V[:, :, rev], W[:, rev, :], d), starts, lengths, w, rcol
    )
    n, J = batch.A.shape[1], starts.size
    for a, b in zip(fast, other, strict=True):
        assert np.all(np.abs(a - b) <= 2 * (n + 5 * J) * EPS * kappa * np.abs(a))


def test_no_input_leaves_the_loop_at_rest():
    # zero set-point and a flat road from rest: e = 0 throughout, ISE = ITSE = 0 exactly
    loop = Loop(ct.tf([1.0], [1.0, 3.0, 3.0, 1.0]))
    sc = Scenario("rest", 20.0, 0.01, setpoint=constant(0.0))
    ((idx, batch),) = batches(loop, PID(), np.array([[2.0, 5.0, 0.0], [1.0, 3.0, 0.0]]))
    out = quadratic_criteria(batch, sc)
    assert np.array_equal(out["ise"], np.zeros(2)) and np.array_equal(out["itse"], np.zeros(2))
