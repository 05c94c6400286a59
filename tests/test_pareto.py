"""Pareto fronts (tuning.pareto) against independent definitions and closed forms.

Dominance is combinatorial: masks are compared exactly with a brute-force O(N²) reading of the
definition. Hypervolumes are compared with hand-computed unions of boxes, with inclusion-exclusion
over all subsets of a small set, with a count of unit cells on an integer grid (exact), and with
pymoo when it is installed. Rounding bounds use gamma(k) = k u / (1 - k u) for k roundings
(Higham, Accuracy and Stability of Numerical Algorithms, 2002, §3.1), u the unit roundoff.
"""

import itertools

import numpy as np
import pytest

from tuning import pareto
from tuning.errors import ConfigError
from tuning.pareto import (
    best_under,
    default_reference,
    front,
    hypervolume,
    knee,
    non_dominated,
)

U = np.finfo(float).eps / 2


def _gamma(k):
    return k * U / (1 - k * U)


def _brute_mask(F):
    """The definition, row by row: finite, dominated by no finite row, no identical earlier row."""
    F = np.asarray(F, dtype=float)
    finite = np.isfinite(F).all(axis=1)
    mask = np.zeros(len(F), dtype=bool)
    for i in np.flatnonzero(finite):
        others = F[finite]
        dominated = ((others <= F[i]).all(axis=1) & (others < F[i]).any(axis=1)).any()
        earlier = F[:i][finite[:i]]
        repeated = (earlier == F[i]).all(axis=1).any()
        mask[i] = not dominated and not repeated
    return mask


def _with_specials(F, rng):
    """F with a few rows made non-finite (NaN, +inf, -inf in one cost) and duplicated rows."""
    F = np.array(F, dtype=float)
    F = np.vstack([F, F[rng.integers(0, len(F), 10)]])  # exact duplicates, later rows
    bad = rng.choice(len(F), 6, replace=False)
    for value, row in zip([np.nan, np.inf, -np.inf] * 2, bad, strict=True):
        F[row, rng.integers(0, F.shape[1])] = value
    return F[rng.permutation(len(F))]


# --- non_dominated and front ---------------------------------------------------------------


@pytest.mark.parametrize("m", [2, 3, 4])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_non_dominated_is_the_definition_with_ties_and_duplicates(m, seed):
    # integer costs in 0..5: many ties in single objectives and many identical rows
    rng = np.random.default_rng(seed)
    F = _with_specials(rng.integers(0, 6, (300, m)), rng)
    np.testing.assert_array_equal(non_dominated(F), _brute_mask(F))


@pytest.mark.parametrize("m", [2, 3])
def test_non_dominated_is_the_definition_on_continuous_costs(m):
    rng = np.random.default_rng(10 + m)
    F = _with_specials(rng.random((500, m)), rng)
    np.testing.assert_array_equal(non_dominated(F), _brute_mask(F))


def test_non_dominated_across_block_boundaries(monkeypatch):
    # blocks of 7 rows: a dominating row and its copies fall in other blocks than the rows
    # they remove (M = 3 uses blocks)
    monkeypatch.setattr(pareto, "BLOCK", 7)
    rng = np.random.default_rng(5)
    F = _with_specials(rng.integers(0, 4, (200, 3)), rng)
    np.testing.assert_array_equal(non_dominated(F), _brute_mask(F))


def test_the_first_of_identical_rows_is_kept():
    F = [[2.0, 1.0], [1.0, 2.0], [2.0, 1.0], [1.0, 2.0], [2.0, 1.0]]
    np.testing.assert_array_equal(non_dominated(F), [True, True, False, False, False])
    np.testing.assert_array_equal(front(F), [1, 0])


def test_non_finite_rows_are_never_on_the_front_and_dominate_nothing():
    # [1, 1] is dominated only by the rows holding -inf and NaN, which do not count
    F = [[-np.inf, 0.0, 0.0], [1.0, 1.0, 1.0], [0.0, np.nan, 0.0], [np.inf, 2.0, 2.0]]
    np.testing.assert_array_equal(non_dominated(F), [False, True, False, False])
    assert non_dominated(np.full((3, 2), np.nan)).tolist() == [False] * 3
    assert non_dominated(np.empty((0, 3))).shape == (0,)


def test_a_whole_plane_of_20000_points_is_non_dominated():
    # integer points (i, j, n - i - j): equal sums, so none is <= another one in every cost
    # (exact integers); the same points + 1 in the third cost are each dominated by one of them
    n = 199
    i, j = np.array([(i, j) for i in range(n + 1) for j in range(n + 1 - i)]).T
    plane = np.column_stack([i, j, n - i - j]).astype(float)
    shifted = plane[::50] + [0.0, 0.0, 1.0]
    F = np.vstack([shifted, plane])
    mask = non_dominated(F)
    assert len(plane) == 20100
    assert not mask[: len(shifted)].any()
    assert mask[len(shifted) :].all()


@pytest.mark.parametrize("m", [2, 3])
def test_front_is_the_mask_sorted_by_the_chosen_objective(m):
    rng = np.random.default_rng(20 + m)
    F = _with_specials(rng.integers(0, 8, (200, m)), rng)
    for order_by in range(m):
        idx = front(F, order_by=order_by)
        assert sorted(idx.tolist()) == np.flatnonzero(_brute_mask(F)).tolist()
        assert (np.diff(F[idx, order_by]) >= 0).all()


# --- hypervolume ---------------------------------------------------------------------------


def test_hypervolume_of_a_staircase_in_2d():
    # by hand, strips between consecutive first costs:
    # (1.25 - 0.5)(3 - 2.5) + (2 - 1.25)(3 - 1.5) + (3 - 2)(3 - 0.25) = 0.375 + 1.125 + 2.75;
    # dyadic operands, so every operation is exact; the tolerance is the bound for 3 positive
    # terms of 2 roundings each and their sum, gamma(8)
    F = [[2.0, 0.25], [0.5, 2.5], [1.25, 1.5]]
    assert hypervolume(F, [3.0, 3.0]) == pytest.approx(4.25, rel=_gamma(8), abs=0)
    # a dominated point, a point on the reference's edge and one beyond it add nothing
    more = F + [[2.5, 2.75], [3.0, 0.0], [0.1, 7.0], [np.nan, 0.0]]
    assert hypervolume(more, [3.0, 3.0]) == pytest.approx(4.25, rel=_gamma(8), abs=0)
    assert hypervolume(F, [0.5, 3.0]) == 0.0  # no point strictly better in the first cost


def test_hypervolume_of_a_union_of_three_boxes_in_3d():
    # boxes [p, (2, 2, 2)] of volume 4 each for p = the unit points; pairwise intersections of
    # volume 2 (the box above (0, 1, 1) and its permutations), the triple one 1 (above
    # (1, 1, 1)): inclusion-exclusion 3*4 - 3*2 + 1 = 7, exact in floating point (integers)
    F = [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]
    assert hypervolume(F, [2.0, 2.0, 2.0]) == 7.0
    # with (0.5, 0.5, 0.5) added, the uncovered part of [0, 2]^3 is [0, 1)^3 (below every unit
    # point in one cost) less [0.5, 1)^3 (no longer below the new point): 8 - (1 - 0.125)
    cube = F + [[0.5, 0.5, 0.5]]
    assert hypervolume(cube, [2.0, 2.0, 2.0]) == pytest.approx(7.125, rel=_gamma(16), abs=0)


def _inclusion_exclusion(P, ref):
    """Volume of the union of the boxes [p, ref]: the alternating sum over all non-empty
    subsets of the volume of their intersection (the box above their componentwise maximum);
    also the sum of the terms' magnitudes, for the rounding bound."""
    P = P[(P < ref).all(axis=1)]
    total = 0.0
    magnitude = 0.0
    for size in range(1, len(P) + 1):
        for subset in itertools.combinations(range(len(P)), size):
            term = np.prod(ref - P[list(subset)].max(axis=0))
            total += (-1) ** (size + 1) * term
            magnitude += term
    return total, magnitude


@pytest.mark.parametrize("m", [2, 3])
@pytest.mark.parametrize("seed", range(4))
def test_hypervolume_against_inclusion_exclusion(m, seed):
    rng = np.random.default_rng(40 + seed)
    P = rng.random((9, m))
    ref = np.full(m, 0.9)  # some points lie beyond it
    expected, magnitude = _inclusion_exclusion(P, ref)
    # inclusion-exclusion: 2^9 terms of M differences and M - 1 products summed, error within
    # gamma(2M + 2^9) times the sum of their magnitudes; the sweep sums at most 9 x 9 positive
    # products of 4 roundings each, within gamma(4 + 2 * 81) of its value
    tol = _gamma(2 * m + 2**9) * magnitude + _gamma(4 + 2 * 81) * expected
    assert hypervolume(P, ref) == pytest.approx(expected, rel=0, abs=tol)


@pytest.mark.parametrize("m", [2, 3])
@pytest.mark.parametrize("seed", range(3))
def test_hypervolume_is_the_count_of_dominated_unit_cells(m, seed):
    # integer points in [0, 11]^m, reference (10, ..., 10): the dominated set is a union of
    # unit cells [c, c + 1] with integer corners c in [0, 9]^m, and a cell is in it exactly when
    # some point p <= c (then [c, c + 1] lies inside [p, ref]). Every operand, product and sum of
    # the hypervolume is an integer below 10^3, so floating point is exact: equality.
    rng = np.random.default_rng(60 + seed)
    L = 10
    P = rng.integers(0, L + 2, (25, m)).astype(float)
    cells = np.array(list(itertools.product(range(L), repeat=m)), dtype=float)
    covered = (P[None, :, :] <= cells[:, None, :]).all(axis=2).any(axis=1)
    assert hypervolume(P, np.full(m, float(L))) == float(covered.sum())


@pytest.mark.parametrize("m", [2, 3])
def test_hypervolume_against_pymoo(m):
    pymoo_hv = pytest.importorskip("pymoo.indicators.hv")
    rng = np.random.default_rng(80 + m)
    for n in (20, 200):
        F = rng.random((n, m))
        F[:, -1] = F[:, -1] * 0.5 + (1 - F[:, :-1].mean(axis=1))  # many points on the front
        ref = F.max(axis=0) * 1.01
        expected = pymoo_hv.HV(ref_point=ref)(F)
        # both sum positive terms (slab areas, boxes), a relative error of order N u each;
        # 1e-12 x N is loose against that (about 4500 N u) and still tight enough to catch a
        # missing or doubled box (relative size of order 1/N^2 here)
        assert hypervolume(F, ref) == pytest.approx(expected, rel=1e-12 * n, abs=0)


# --- default_reference ---------------------------------------------------------------------


def test_default_reference_is_the_nadir_plus_a_tenth_of_the_range():
    # front: (1, 5), (2, 3), (4, 1); (3, 4) is dominated by (2, 3) and the NaN row is ignored:
    # nadir (4, 5), range (3, 4) (exact: integers), reference (4.3, 5.4): the margin 0.1 is
    # itself rounded to binary, then one product and one sum round, and so does the literal
    # expected value 4.3: four roundings, gamma(4) relative. The bound holds on any IEEE-754
    # binary64 machine: each is a correctly rounded operation (NumPy evaluates the product
    # into a temporary before the sum, so no fused multiply-add can change it)
    F = [[1.0, 5.0], [3.0, 4.0], [2.0, 3.0], [4.0, 1.0], [np.nan, 0.0], [9.0, 9.0]]
    np.testing.assert_allclose(default_reference(F), [4.3, 5.4], rtol=_gamma(4), atol=0)
    # margin 0.5, range and nadir are exact in binary: 5.5 and 7.0 are computed exactly
    np.testing.assert_array_equal(default_reference(F, margin=0.5), [5.5, 7.0])
    np.testing.assert_array_equal(default_reference(F, margin=0), [4.0, 5.0])


def test_default_reference_of_a_range_of_zero():
    # one front point: its range is replaced by max(|nadir|, 1) per objective
    # (2, -3): (2 + 0.1 * 2, -3 + 0.1 * 3); (0, 0.5): (0 + 0.1 * 1, 0.5 + 0.1 * 1)
    np.testing.assert_allclose(
        default_reference([[2.0, -3.0], [2.0, -1.0]]), [2.2, -2.7], rtol=_gamma(2)
    )
    np.testing.assert_allclose(default_reference([[0.0, 0.5]]), [0.1, 0.6], rtol=_gamma(2))
    # so every front point adds to the hypervolume: (0.1 - 0) * (0.6 - 0.5)
    F = [[0.0, 0.5]]
    assert hypervolume(F, default_reference(F)) == pytest.approx(0.01, rel=_gamma(8))


# --- knee ----------------------------------------------------------------------------------


@pytest.mark.parametrize("scale", [1.0, 100.0])
def test_knee_of_the_hyperbola_is_at_one(scale):
    # front y = c/x on [0.1, 10]: normalised, x' = (x - 0.1)/9.9 and y' = (1/x - 0.1)/9.9 for
    # any c, and the distance to the line x' + y' = 1 is largest where x + 1/x is least, x = 1
    # (closed form); on a grid of spacing h the knee is a grid neighbour of 1
    x = np.linspace(0.1, 10.0, 1000)
    h = x[1] - x[0]
    rng = np.random.default_rng(3)
    on = np.column_stack([x, scale / x])
    off = on[rng.integers(0, len(x), 100)] * 1.05  # dominated
    F = np.vstack([off, on, [[np.nan, 0.0], [0.0, np.inf]]])
    perm = rng.permutation(len(F))
    F = F[perm]
    k = knee(F)
    assert abs(F[k, 0] - 1.0) <= h
    assert abs(F[k, 1] - scale) <= scale * h / (1 - h)  # |c/x - c| for |x - 1| <= h


def test_knee_of_a_3d_sphere_front_is_its_centre():
    # f = (1, 1, 1) - v/|v| for v on the grid i + j + k = 30 of the unit simplex: points of the
    # unit sphere about (1, 1, 1), all non-dominated; extremes (0, 1, 1) and permutations, plane
    # sum f = 2, signed distance (|v|_1/|v|_2 - 1)/sqrt 3, largest at the simplex's centre
    # v = (10, 10, 10) (closed form; its neighbours are below it by O(1/30^2), far above rounding)
    n = 30
    v = np.array([(i, j, n - i - j) for i in range(n + 1) for j in range(n + 1 - i)], float)
    F = 1.0 - v / np.linalg.norm(v, axis=1, keepdims=True)
    assert non_dominated(F).all()
    k = knee(F)
    np.testing.assert_array_equal(v[k], [10.0, 10.0, 10.0])


def test_knee_with_an_objective_constant_on_the_front():
    # the third objective is constant: the extreme points do not span a plane with a positive
    # normal, the plane sum f' = 1 is used, and the knee is the 2-D one at x = 1 (closed form
    # as in the hyperbola test)
    x = np.linspace(0.1, 10.0, 1000)
    F = np.column_stack([x, 1.0 / x, np.full_like(x, 5.0)])
    assert abs(F[knee(F), 0] - 1.0) <= x[1] - x[0]


def test_knee_of_one_point_and_of_duplicates():
    assert knee([[np.nan, 1.0], [3.0, 4.0], [3.0, 4.0]]) == 1


# --- best_under ----------------------------------------------------------------------------


def test_best_under_on_the_hyperbola():
    # x = k/10, y = 1/x: y <= 2 holds from x = 0.5 on (1/0.5 = 2 exactly), so the least x under
    # it is 0.5; x <= 3.05 holds up to x = 3.0, where y = 1/3 is least
    x = np.arange(1, 101) / 10
    rng = np.random.default_rng(7)
    F = np.column_stack([x, 1.0 / x])[rng.permutation(100)]
    assert F[best_under(F, 0, {1: 2.0})].tolist() == [0.5, 2.0]
    assert F[best_under(F, 1, {0: 3.05})].tolist() == [3.0, 1.0 / 3.0]
    assert F[best_under(F, 0, {})].tolist() == [0.1, 10.0]
    assert F[best_under(F, 0, {1: np.inf})].tolist() == [0.1, 10.0]


def test_best_under_with_two_bounds_in_3d():
    # (x, 1/x, (x - 3)^2): all non-dominated (the first two already are); x <= 2 and 1/x <= 2
    # leave x in [0.5, 2], where (x - 3)^2 is least at x = 2
    x = np.arange(1, 101) / 10
    F = np.column_stack([x, 1.0 / x, (x - 3.0) ** 2])
    assert F[best_under(F, 2, {0: 2.0, 1: 2.0}), 0] == 2.0


def test_best_under_when_nothing_meets_the_bounds():
    F = [[1.0, 3.0], [2.0, 2.0], [3.0, 1.0]]
    with pytest.raises(ConfigError, match=r"objective 1 <= 0.5 .*least.* 1\b") as err:
        best_under(F, 0, {1: 0.5})
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    ("objective", "bounds", "match"),
    [
        (0, {0: 1.0}, "other than the one minimised"),
        (2, {1: 1.0}, "objective index 0 to 1"),
        (0, {5: 1.0}, "a key of bounds must be an objective index"),
        (0, {1: np.nan}, "bound on objective 1 must be a number"),
        (0, {1: "2"}, "bound on objective 1 must be a number"),
        (0, [1.0], "bounds must be a mapping"),
    ],
)
def test_best_under_bad_input(objective, bounds, match):
    with pytest.raises(ConfigError, match=match) as err:
        best_under([[1.0, 3.0], [2.0, 2.0]], objective, bounds)
    assert "\n" not in str(err.value)


# --- bad input -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "F",
    [
        np.ones((5, 1)),  # M = 1
        np.ones(5),  # not a table
        np.ones((2, 2, 2)),
        [["a", "b"], ["c", "d"]],
        [[1.0, 2.0], [3.0]],  # ragged
        np.ones((3, 2)) * (1 + 1j),
    ],
)
@pytest.mark.parametrize("function", [non_dominated, front, knee, default_reference])
def test_bad_costs_are_one_line_errors(F, function):
    with pytest.raises(ConfigError, match="costs must be") as err:
        function(F)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    ("F", "ref", "match"),
    [
        (np.ones((3, 4)), np.full(4, 2.0), "2 or 3 objectives only"),
        (np.ones((3, 1)), [2.0], "at least 2 objectives"),
        (np.ones((3, 2)), 2.0, "2 finite numbers"),
        (np.ones((3, 2)), [2.0, 2.0, 2.0], "2 finite numbers"),
        (np.ones((3, 3)), [[2.0, 2.0, 2.0]], "3 finite numbers"),
        (np.ones((3, 2)), [2.0, np.nan], "2 finite numbers"),
        (np.ones((3, 2)), [2.0, np.inf], "2 finite numbers"),
        (np.ones((3, 2)), ["x", "y"], "2 finite numbers"),
    ],
)
def test_hypervolume_bad_input(F, ref, match):
    with pytest.raises(ConfigError, match=match) as err:
        hypervolume(F, ref)
    assert "\n" not in str(err.value)


def test_other_bad_input():
    nan_rows = np.full((4, 2), np.nan)
    for call in (lambda: knee(nan_rows), lambda: default_reference(nan_rows)):
        with pytest.raises(ConfigError, match="no finite row"):
            call()
    with pytest.raises(ConfigError, match="no finite row"):
        best_under(nan_rows, 0, {})
    with pytest.raises(ConfigError, match="order_by must be an objective index 0 to 1"):
        front(np.ones((3, 2)), order_by=2)
    for margin in (-0.1, np.nan, "0.1", None):
        with pytest.raises(ConfigError, match="margin must be a finite number >= 0"):
            default_reference(np.ones((3, 2)), margin=margin)
