"""Reproduction of the paper's Table 4 (scenario 1 step metrics) and Table 5 (integrals).

Expected values are the paper's. Tolerances, and the cells where the paper disagrees with
its own loop, are explained in the README ("Reproducing the paper").
"""

import math

import pytest

from tuning.paper import TABLE4, TABLE5

# cells where the paper's own loop does not give the published number (measured: see README)
KNOWN_DIFFERENT = {("PI(TL)", "peak_time"), ("PID(ZN)", "settling_time")}


def _get(resp, key):
    return float(resp[key][0])


# PID(OPT) with the ideal derivative does not follow Table 4: tested below
@pytest.mark.parametrize("name", [n for n in TABLE4 if n != "PID(OPT)"])
def test_table4(scenario1_responses, name):
    os_, tp, tr, ts, ess = TABLE4[name]
    r = scenario1_responses[name]
    # overshoot: the table's values are read off plots; 3 % relative covers every row
    assert _get(r, "overshoot") == pytest.approx(os_, rel=0.03)
    # peak time: the peaks are broad and the paper's times lie on a coarse grid; at the
    # paper's peak time our response is within 1 % of its peak, and the overshoot there is
    # the paper's overshoot to 0.6 percentage points (the paper read both off coarse samples)
    if (name, "peak_time") not in KNOWN_DIFFERENT:
        k = int(round(tp / 0.01))
        assert r.y[0, k] >= 0.99 * r.y[0].max()
        assert (r.y[0, k] - 0.05) / 0.05 * 100 == pytest.approx(os_, abs=0.6)
    # rise time: the paper's match the time to first reach the set-point; within 0.25 s
    assert _get(r, "rise_time_first") == pytest.approx(tr, abs=0.25)
    # settling: +-5 % band around the set-point, the table on a 0.5 s grid; within 2.5 s
    if ts is None:
        assert math.isinf(_get(r, "settling_time"))
    elif (name, "settling_time") not in KNOWN_DIFFERENT:
        assert _get(r, "settling_time") == pytest.approx(ts, abs=2.5)
    # steady-state error: P's 0.0062 is rounded from the plot (its own text says the
    # output settles at 0.0435, i.e. 0.0065); 5 % relative; 0 elsewhere
    if ess:
        assert _get(r, "steady_state_error") == pytest.approx(ess, rel=0.05)
    else:
        assert abs(_get(r, "steady_state_error")) < 1e-9


def test_known_differences_are_as_documented(scenario1_responses):
    # the two cells the README reports as the paper's inconsistencies, measured here; the
    # tolerances are the README's rounding of them (two 0.01 s samples; 0.1 s), not rounding
    # error: a sample time or an interpolated crossing moves by rounding only (< 1e-11
    # relative with other BLAS kernels and numba's generic code, measured), unless a sample
    # sits within rounding of the peak or the band edge
    assert _get(scenario1_responses["PI(TL)"], "peak_time") == pytest.approx(6.96, abs=0.02)
    assert _get(scenario1_responses["PID(ZN)"], "settling_time") == pytest.approx(134.7, abs=0.1)


def test_ideal_derivative_opt_pid_differs_from_table4(scenario1_responses):
    # the GA PID with eq. (7)'s ideal derivative overshoots 65.2 %, not 59 %: Table 4's row
    # comes from a filtered derivative (N = 100); measured values, see the README
    r = scenario1_responses["PID(OPT)"]
    assert _get(r, "overshoot") == pytest.approx(65.2, abs=0.1)
    assert _get(r, "settling_time") == pytest.approx(5.17, abs=0.02)


# the paper's PID(OPT) integrals follow no common ratio (README)
@pytest.mark.parametrize("name", [n for n in TABLE5 if n != "PID(OPT)"])
def test_table5_up_to_the_measured_factor(scenario1_responses, name):
    # by definition, every integral is half the paper's: paper/ours = 2 within 3 % for all
    # four criteria (the paper's 2-3 significant digits allow ~1 %; IMC's ISE is 2.05)
    r = scenario1_responses[name]
    for key, paper_value in zip(("ise", "iae", "itse", "itae"), TABLE5[name], strict=True):
        assert paper_value / _get(r, key) == pytest.approx(2.0, rel=0.03), key
