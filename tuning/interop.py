"""python-control in and out: plants from its systems, tuned controllers and loops as its systems.

In: a SISO continuous-time ``control.TransferFunction`` or ``control.StateSpace`` becomes a
`LinearPlant` (`plant_from_control`). Out: the PID of a structure and gains as a
``control.TransferFunction`` (`pid_transfer_function`), and the closed loop of a `Loop` as a
``control.StateSpace`` (`closed_loop`), so that ``bode``, ``margin``, ``step_response`` and the
rest of python-control apply to what was tuned.
"""

from __future__ import annotations

from typing import Any

import control as ct
import numpy as np

from tuning.controllers import IMC, PID, Gains
from tuning.errors import ConfigError
from tuning.loop import Loop
from tuning.plant import LinearPlant, plant_from_ss, plant_from_tf


def plant_from_control(sys: Any, name: str | None = None) -> LinearPlant:
    """A `LinearPlant` from a python-control system.

    Parameters
    ----------
    sys : control.TransferFunction or control.StateSpace
        SISO and continuous time; a state-space system keeps its realisation (and its
        states), a transfer function is realised in controllable canonical form.
    name : str, optional
        Name of the plant (default: the system's own name).

    Returns
    -------
    LinearPlant
        Without a disturbance input.
    """
    if isinstance(sys, LinearPlant):
        return sys
    if not isinstance(sys, ct.TransferFunction | ct.StateSpace):
        raise ConfigError(
            f"a plant must be a tuning.LinearPlant, a control.TransferFunction or a "
            f"control.StateSpace (got {type(sys).__name__})"
        )
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise ConfigError(
            f"the plant must be SISO (got {sys.noutputs} outputs and {sys.ninputs} inputs); "
            "select one channel, e.g. sys[0, 0]"
        )
    if sys.dt not in (0, None):
        raise ConfigError(
            f"the plant must be continuous time (got a sampled system, dt = {sys.dt}); "
            "convert it with control.d2c or give the continuous model"
        )
    name = name or getattr(sys, "name", None) or "plant"
    if isinstance(sys, ct.TransferFunction):
        num = np.atleast_1d(np.asarray(sys.num[0][0], dtype=float))
        den = np.atleast_1d(np.asarray(sys.den[0][0], dtype=float))
        return plant_from_tf(num.tolist(), den.tolist(), name=name)
    A = np.asarray(sys.A, dtype=float)
    if A.shape[0] == 0:
        raise ConfigError("the plant has no states (a static gain); give a dynamic system")
    B = np.asarray(sys.B, dtype=float)[:, 0]
    C = np.asarray(sys.C, dtype=float)[0, :]
    D = float(np.asarray(sys.D, dtype=float)[0, 0])
    return plant_from_ss(A.tolist(), B.tolist(), C.tolist(), D, name=name)


def pid_transfer_function(gains: Gains, structure: PID | None = None) -> ct.TransferFunction:
    """The PID of ``gains`` in its ``structure`` as a python-control transfer function.

    Parameters
    ----------
    gains : Gains
        Kc (units of u per unit of y), τI and τD (s).
    structure : PID, optional
        The derivative filter ``τD s/(τD/N s + 1)`` (ideal derivative when ``filter_n`` is
        None: an improper transfer function) and what the derivative acts on.

    Returns
    -------
    control.TransferFunction
        With the derivative on the error, the SISO ``C(s) = U/E``, input ``e``. With the
        derivative on the measurement, the 1×2 system ``U = C_r(s) R − C_y(s) Y`` with inputs
        ``r`` and ``y``: ``C_r = Kc (1 + 1/(τI s))`` and ``C_y = Kc (1 + 1/(τI s) + D(s))``, so
        that ``−C_y`` closes the loop and ``C_y`` alone is the loop's feedback controller.
    """
    structure = structure or PID()
    kc, ti, td = gains.as_row()
    s = ct.tf("s")
    pi = ct.tf([kc], [1.0]) if not np.isfinite(ti) else kc * (1 + 1 / (ti * s))
    if td > 0:
        if structure.filter_n is None:
            d = ct.tf([kc * td, 0.0], [1.0])
        else:
            d = ct.tf([kc * td, 0.0], [td / structure.filter_n, 1.0])
    else:
        d = ct.tf([0.0], [1.0])
    if structure.derivative == "error":
        return ct.tf(pi + d, inputs="e", outputs="u", name="pid")
    c_y = pi + d
    num = [[list(np.atleast_1d(pi.num[0][0])), list(-np.atleast_1d(c_y.num[0][0]))]]
    den = [[list(np.atleast_1d(pi.den[0][0])), list(np.atleast_1d(c_y.den[0][0]))]]
    return ct.tf(num, den, inputs=["r", "y"], outputs="u", name="pid")


def closed_loop(loop: Loop, controller: PID | IMC, gains: Gains | None = None) -> ct.StateSpace:
    """The closed loop of one controller, set-point to plant output, as a python-control system.

    Parameters
    ----------
    loop : Loop
        Plant, actuator and sensor, as simulated.
    controller : PID or IMC
        A PID structure (with ``gains``) or an IMC design.
    gains : Gains, optional
        Required for a PID.

    Returns
    -------
    control.StateSpace
        Input ``r``, outputs ``y`` (the plant output) and ``u`` (the control input), the very
        matrices the simulator discretises (states: plant, controller and actuator, sensor).
    """
    from tuning.simulation import batches

    if isinstance(controller, PID):
        if gains is None:
            raise ConfigError("closed_loop of a PID needs its gains")
        K = gains.as_row()[None]
    else:
        K = None
    ((_, batch),) = batches(loop, controller, K)
    C = np.vstack([batch.Cy[0], batch.Cu[0]])
    D = np.array([[batch.Dy[0, 0]], [batch.Du[0, 0]]])
    return ct.ss(
        batch.A[0], batch.B[0][:, :1], C, D, inputs="r", outputs=["y", "u"], name="closed loop"
    )
