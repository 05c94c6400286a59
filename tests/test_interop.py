"""python-control in and out, and loops without actuator or sensor lag, against python-control.

Every expected value here is python-control's own computation on the same system (its
``feedback``, ``forced_response``, frequency response), or a closed form (the IMC's target).
"""

import control as ct
import numpy as np
import pytest

from tuning import load
from tuning.controllers import IMC, PID, Gains
from tuning.errors import ConfigError
from tuning.interop import closed_loop, pid_transfer_function, plant_from_control
from tuning.loop import Loop
from tuning.scenario import Scenario
from tuning.signals import constant
from tuning.simulation import simulate

from conftest import PAPER

G3 = ct.tf([1.0], [1.0, 3.0, 3.0, 1.0])  # 1/(s+1)^3
STEP = Scenario("step", 20.0, 0.01, setpoint=constant(1.0))
T = STEP.time()
# Tolerance of a time-domain comparison: both sides are exact for a constant input (our
# zero-order hold; python-control's forced_response interpolates the input linearly, which is
# the same for a constant), so they differ by the rounding of 2,000 steps of a well-damped
# 3rd- to 6th-order recursion: ~2000 · n · eps ≈ 3e-12 relative to the peak; 1e-9 leaves room.
TIME_TOL = 1e-9


def _two_dof_reference(gains, structure, plant):
    """y for a unit step from python-control: U = C_r R − C_y Y, closed around the plant."""
    c = pid_transfer_function(gains, structure)
    c_r, c_y = (c, c) if c.ninputs == 1 else (c[0, 0], -c[0, 1])
    t_ry = ct.minreal(c_r * plant / (1 + c_y * plant), verbose=False)
    return ct.forced_response(t_ry, T, np.ones_like(T)).outputs


@pytest.mark.parametrize(
    "structure",
    [PID("measurement", 10.0), PID("error", 10.0), PID("measurement", 4.0)],
    ids=["measurement-N10", "error-N10", "measurement-N4"],
)
def test_loop_without_lags_matches_python_control(structure):
    gains = Gains(2.0, 2.0, 0.5)
    resp = simulate(Loop(G3, None, None), STEP, structure, gains.as_row()[None], trajectories=True)
    ref = _two_dof_reference(gains, structure, G3)
    assert np.max(np.abs(resp.y[0] - ref)) <= TIME_TOL * np.max(np.abs(ref))


def test_plant_with_feedthrough_closes_the_algebraic_loop_exactly():
    # G = (s + 2)/(s + 1) has D = 1: with a PI and no sensor lag, u depends on y at the same
    # instant; the loop is solved as u = k (...) with k = 1/(1 + Kc D)
    plant = ct.tf([1.0, 2.0], [1.0, 1.0])
    gains = Gains(0.5, 1.0)
    resp = simulate(Loop(plant, None, None), STEP, PID(), gains.as_row()[None], trajectories=True)
    c = pid_transfer_function(gains)
    ref = ct.forced_response(ct.feedback(c * plant, 1), T, np.ones_like(T)).outputs
    assert np.max(np.abs(resp.y[0] - ref)) <= TIME_TOL * np.max(np.abs(ref))


def test_ideal_derivative_without_actuator_is_a_one_line_error():
    with pytest.raises(ConfigError, match="derivative filter"):
        simulate(Loop(G3, None, None), STEP, PID(), np.array([[1.0, 1.0, 0.5]]))


def test_imc_without_lags_gives_its_closed_form():
    # exact model, no lags: Y/R = 1/(λ s + 1)^r with r = the relative degree 3
    lam = 2.0
    resp = simulate(Loop(G3, None, None), STEP, IMC(lam), None, trajectories=True)
    target = ct.tf([1.0], np.poly([-1 / lam] * 3) * lam**3)
    ref = ct.forced_response(target, T, np.ones_like(T)).outputs
    # the IMC's cascade has its integrator and filter poles on a circle of radius 1/λ: a
    # well-conditioned realisation, same rounding argument as TIME_TOL
    assert np.max(np.abs(resp.y[0] - ref)) <= TIME_TOL


def test_closed_loop_of_the_paper_equals_python_control_feedback():
    # the suspension with its actuator and sensor lags, the paper's filtered GA PID
    cfg = load(PAPER)
    spec = cfg.controller("PID(OPT) N=100")
    cl = closed_loop(cfg.loop, spec.controller, spec.gains)
    gp = ct.tf(cfg.loop.plant.gp.num, cfg.loop.plant.gp.den)
    gv, gm = ct.tf([1.0], [10.0, 1.0]), ct.tf([1.0], [30.0, 1.0])
    c = pid_transfer_function(spec.gains, spec.controller)
    ref = ct.feedback(c * gv * gp, gm)
    # frequency responses of two realisations of one rational function: the polynomial
    # evaluation of the reference loses ~cond · eps with coefficients spanning 1e-4..1e9;
    # 1e-7 relative is a margin of ~1e3 over that
    for w in (0.01, 0.3, 2.2, 21.0, 100.0):
        a, b = complex(cl[0, 0](1j * w)), complex(ref(1j * w))
        assert abs(a - b) <= 1e-7 * abs(b), w


def test_closed_loop_step_response_equals_the_simulator():
    cfg = load(PAPER)
    spec = cfg.controller("PID(OPT) N=100")
    sc = Scenario("s", 20.0, 0.01, setpoint=constant(0.05))
    ours = spec.simulate(cfg.loop, sc, trajectories=True)
    ref = ct.forced_response(closed_loop(cfg.loop, spec.controller, spec.gains), sc.time(), 0.05)
    # the same matrices, python-control's discretisation against ours: rounding only
    assert np.max(np.abs(ours.y[0] - ref.outputs[0])) <= TIME_TOL * np.max(np.abs(ours.y[0]))
    assert np.max(np.abs(ours.u[0] - ref.outputs[1])) <= TIME_TOL * np.max(np.abs(ours.u[0]))


def test_plants_come_in_from_python_control():
    for sys in (G3, ct.ss(G3), ct.tf([2.0, 1.0], [1.0, 0.0, 4.0])):
        p = plant_from_control(sys)
        for w in (0.1, 1.0, 7.0):
            direct = complex(sys(1j * w))
            ours = p.C @ np.linalg.solve(1j * w * np.eye(p.n_states) - p.A, p.B) + p.D
            # a solve of a 3×3 system: cond(jωI − A) · eps, well below 1e-10 for these
            assert abs(ours - direct) <= 1e-10 * abs(direct)


@pytest.mark.parametrize(
    "sys,match",
    [
        (ct.tf([[[1.0], [1.0]]], [[[1.0, 1.0], [1.0, 2.0]]]), "SISO"),
        (ct.tf([1.0], [1.0, 0.5], dt=0.1), "continuous time"),
        ("1/(s+1)", "control.TransferFunction"),
    ],
)
def test_bad_plants_are_one_line_errors(sys, match):
    with pytest.raises(ConfigError, match=match):
        plant_from_control(sys)


def test_loop_takes_a_python_control_plant():
    loop = Loop(G3)  # no lags unless given
    assert loop.plant.n_states == 3 and loop.tau_v is None and loop.tau_m is None
