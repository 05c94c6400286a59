"""The IMC on ordinary plants: closed forms where it applies, one-line refusals where it does not.

With an exact model and no lags, IMC's closed loop is its filter, ``Y/R = 1/(λ s + 1)^r``
(eqs. 9–10, r the model's relative degree, at least 1): that closed form is the reference.
"""

import control as ct
import numpy as np
import pytest

from tuning.controllers import IMC
from tuning.errors import ConfigError
from tuning.loop import Loop
from tuning.scenario import Scenario
from tuning.signals import constant
from tuning.simulation import simulate

STEP = Scenario("step", 30.0, 0.01, setpoint=constant(1.0))
LAM = 2.0
# The controller's zeros are the plant's poles found by np.roots (backward stable: the
# polynomial they rebuild equals the plant's to ~n·eps in its coefficients), so the
# cancellation is exact to rounding; both sides are exact for a constant input (ZOH and
# python-control's interpolation agree), leaving the rounding of 3,000 steps: ~1e-12. 1e-9
# is a margin of 1e3 over that.
TOL = 1e-9

PLANTS = {
    "1/(s+1)": (ct.tf([1.0], [1.0, 1.0]), 1),
    "1/(s+1)^3": (ct.tf([1.0], [1.0, 3.0, 3.0, 1.0]), 3),
    # 0.5 + 1/(s+1) = (0.5 s + 1.5)/(s+1): D != 0, relative degree 0, so r = 1
    "ss with D": (ct.ss([[-1.0]], [[1.0]], [[1.0]], [[0.5]]), 1),
    "(s+3)/((s+1)(s+2)(s+4)(s+5))": (
        ct.tf([1.0, 3.0], np.poly([-1.0, -2.0, -4.0, -5.0])),
        3,
    ),
    "6th order, poles -1..-6": (ct.tf([720.0], np.poly(-np.arange(1.0, 7.0))), 6),
    # 39 poles over two decades, 38 zeros between them: the roots of its 38th-degree numerator
    # are meaningless in double precision, its zeros from the realisation (QZ) are not
    "39th order": (
        ct.ss(np.diag(-np.logspace(-1, 1, 39)), np.ones((39, 1)), np.ones((1, 39)), [[0.0]]),
        1,
    ),
}


@pytest.mark.parametrize("name", list(PLANTS))
def test_imc_closed_loop_is_its_filter(name):
    plant, r = PLANTS[name]
    resp = simulate(Loop(plant, None, None), STEP, IMC(LAM), None, trajectories=True)
    target = ct.tf([1.0], np.poly([-1.0 / LAM] * r) * LAM**r)
    ref = ct.forced_response(target, STEP.time(), np.ones(STEP.n_steps + 1)).outputs
    assert resp.stable[0]
    assert np.max(np.abs(resp.y[0] - ref)) <= TOL


@pytest.mark.parametrize(
    "plant,imc,match",
    [
        (ct.tf([1.0], [1.0, 0.0]), IMC(LAM), "stable plant"),  # an integrator
        (ct.tf([1.0], [1.0, -1.0]), IMC(LAM), "stable plant"),
        (ct.tf([-1.0, 1.0], [1.0, 3.0, 2.0]), IMC(LAM), "minimum-phase"),
        (ct.tf([1.0], [1.0, 3.0, 3.0, 1.0]), IMC(LAM, 500), "order <= 20"),
        (ct.tf([1.0], [1.0, 3.0, 3.0, 1.0]), IMC(LAM, 2), "order >= 3"),
        (ct.tf([1.0], [1.0, 3.0, 3.0, 1.0]), IMC(1e300), "out of range"),
        (ct.tf([1.0], [1.0, 3.0, 3.0, 1.0]), IMC(1e-300), "out of range"),
    ],
)
def test_imc_refuses_in_one_line(plant, imc, match):
    with pytest.raises(ConfigError, match=match) as info:
        simulate(Loop(plant, None, None), STEP, imc, None)
    assert "\n" not in str(info.value)
