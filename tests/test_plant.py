"""The model against Table 2 and against python-control's independent ss→tf conversion."""

import control as ct
import numpy as np
import pytest

from tuning.errors import ConfigError
from tuning.plant import QuarterCar, plant_from_ss, plant_from_tf


def test_gp_numerator_is_table2():
    # Table 2: Gp numerator 283 s^2 + 124660 (Ms + Mus = 283, Kus = 124660), exactly
    assert QuarterCar().gp().num.tolist() == [283.0, 0.0, 124660.0]


def test_gd_numerator_is_table2():
    # Table 2: Gd numerator -30292380 s^2 (= -Kus * Ms), exactly
    assert QuarterCar().gd().num.tolist() == [-30292380.0, 0.0, 0.0]


def test_denominator_is_table2_expression():
    # Table 2's denominator, multiplied out here independently of the code's formula:
    # (243 s^2 + 370 s + 14671)(40 s^2 + 370 s + 139331) - (370 s + 14671)^2
    expected = np.convolve([243, 370, 14671], [40, 370, 139331]).astype(float)
    expected[2:] -= np.convolve([370, 14671], [370, 14671])
    assert np.array_equal(QuarterCar().denominator(), expected)
    assert expected.tolist() == [9720, 104710, 34444273, 46124200, 1828886860]


@pytest.mark.parametrize("s", [0.1j, 1j, 20j, 3 + 5j, 100j])
def test_state_space_matches_transfer_functions(s):
    # eq. (6) against eq. (5) evaluated directly, C (sI - A)^-1 B, to rounding (1e-10: the
    # solve loses ~cond(sI - A) * eps at low frequency)
    car = QuarterCar()
    A, B, E, C, _ = car.state_space()
    for col, tf in ((B, car.gp()), (E, car.gd())):
        direct = C @ np.linalg.solve(s * np.eye(4) - A, col)
        assert abs(tf(s) - direct) <= 1e-10 * abs(direct)


def test_python_control_ss2tf_agrees_away_from_the_zeros():
    # python-control's numerical ss->tf leaves ~1e-15 s^3 terms (why the code uses the closed
    # form); away from the zeros at +-20.99j it agrees with eq. (6) to 1e-8
    car = QuarterCar()
    A, B, _, C, _ = car.state_space()
    sys = ct.ss2tf(ct.ss(A, B[:, None], C[None], [[0.0]]))
    for s in (0.1j, 1j, 3 + 5j):
        assert abs(car.gp()(s) - complex(sys(s))) <= 1e-8 * abs(car.gp()(s))


def test_static_deflection_closed_form():
    # Gp(0) = Kus / (Ks Kus) = 1/Ks: 3500 N settles at 3500/14671 = 0.2386 m (Section 2.4)
    assert QuarterCar().linear_plant().dc_gain() * 3500 == pytest.approx(3500 / 14671, rel=1e-12)
    assert 3500 / 14671 == pytest.approx(0.2386, abs=5e-5)


@pytest.mark.parametrize("key", ["ms", "mus", "ks", "kus"])
def test_non_positive_parameters_are_rejected(key):
    with pytest.raises(ConfigError, match=f"plant.{key} must be"):
        QuarterCar(**{key: -1.0})


def test_generic_tf_plant_matches_python_control():
    p = plant_from_tf([2.0, 1.0], [1.0, 3.0, 2.0, 0.5])
    ref = ct.tf([2.0, 1.0], [1.0, 3.0, 2.0, 0.5])
    sys = ct.ss2tf(ct.ss(p.A, p.B[:, None], p.C[None], [[p.D]]))
    for s in (0.3j, 2j, 1 + 1j):
        assert abs(complex(sys(s)) - complex(ref(s))) <= 1e-12 * abs(complex(ref(s)))


U = np.finfo(float).eps / 2  # unit roundoff of IEEE-754 double precision


def _gamma(m):
    return m * U / (1 - m * U)


def _leverrier_magnitudes(A, col, C):
    """|C| Ñ_k |col|, k = 0..n-1: the Faddeev-Leverrier recurrence run on magnitudes."""
    n = A.shape[0]
    Nabs, out = np.eye(n), []
    for k in range(1, n + 1):
        out.append(np.abs(C) @ Nabs @ np.abs(col))
        M = np.abs(A) @ Nabs
        Nabs = M + np.trace(M) / k * np.eye(n)
    return np.array(out)


@pytest.mark.parametrize(
    "which,table2", [("gp", [283.0, 0.0, 124660.0]), ("gd", [-30292380.0, 0.0, 0.0])]
)
def test_generic_ss_plant_tf_has_no_spurious_terms(which, table2):
    # from the quarter car's own matrices the numerators must come back as Table 2's:
    # 283 s^2 + 124660 and -30292380 s^2 over 9720 s^4 + ..., relative degree 2, with the
    # s^3 and s^1 terms (and Gd's s^0) exactly zero. Those are exactly zero for the stored
    # matrices too (C B = 0; the s^1 term of Y/U is -(c1 + c2)(b1 + b2) + (c1 + c2)(b1 + b2)
    # with c1 = fl(cs/ms), b1 = fl(1/ms), ...), and _ss_to_tf zeroes any coefficient below
    # twice its rounding bound, so == 0 holds on any IEEE-754 machine.
    car = QuarterCar()
    A, B, E, C, _ = car.state_space()
    col = B if which == "gp" else E
    p = plant_from_ss(A.tolist(), B.tolist(), C.tolist(), 0.0, E.tolist())
    tf = getattr(p, which)
    assert tf.relative_degree == 2 and tf.num.size == 3
    assert tf.den[0] == 1.0  # np.poly is monic
    expected = np.array(table2) / 9720  # over Table 2's quartic made monic
    # tolerance of each coefficient of s^(3-k): the computation's rounding bound (k (2n + 1)
    # + 2n + 2 roundings, doubled, as in _ss_to_tf's docstring), plus k + 2 roundings of the
    # data (each entry of A, B, E is a rounded quotient and every term of C N_k B is a product
    # of k + 2 of them), plus the rounding of the expected quotient
    n = 4
    k = np.arange(1, n)
    size = _leverrier_magnitudes(A, col, C)[1:]
    m = k * (2 * n + 1) + 2 * n + 2
    tol = (2 * _gamma(m) + _gamma(k + 2)) * size + U * np.abs(expected)
    assert np.all(np.abs(tf.num - expected) <= tol), (tf.num - expected, tol)
    assert np.all(tol < 1e-6 * np.max(np.abs(expected)))  # a bound that still says something
    assert tf.num[1] == 0.0 and (which == "gp" or tf.num[2] == 0.0)


def test_improper_tf_plant_is_rejected():
    with pytest.raises(ConfigError, match="improper"):
        plant_from_tf([1.0, 0.0, 0.0], [1.0, 1.0])
