"""tuning: tune PID controllers by closed-loop optimisation.

The reference plant is the quarter-car active suspension of the paper described in
``docs/paper.md``; any SISO linear plant works, python-control systems included.

One call does a whole job::

    import control as ct
    import tuning

    result = tuning.tune(ct.tf([1], [1, 3, 3, 1]), tuner="de", budget=1500, seed=1)
    result.gains, result.cost           # Kc, τI, τD and the ISE
    result.controller()                 # the PID as a control.TransferFunction
    result.closed_loop()                # the loop as a control.StateSpace

`tune`, `simulate`, `compare` and `resume` take a config (a TOML path or a `Config`) or a plant;
the nouns they work with (`Loop`, `Scenario`, `Problem`, `Result`, `Gains`, ...) are here too,
with the registries of tuners and objectives for plugins.
"""

from tuning.api import compare, resume, simulate, step_scenario, tune
from tuning.config import Config, ControllerSpec, load
from tuning.controllers import IMC, PID, Gains
from tuning.errors import ConfigError
from tuning.interop import closed_loop, pid_transfer_function, plant_from_control
from tuning.loop import Loop
from tuning.objectives import OBJECTIVES, Objective, register_objective
from tuning.plant import LinearPlant, QuarterCar, TransferFunction, plant_from_ss, plant_from_tf
from tuning.problem import Bounds, Problem
from tuning.result import Result
from tuning.scenario import Scenario
from tuning.session import CompareInterrupted, RunInterrupted
from tuning.signals import PiecewiseConstant, constant, random_bumps, table
from tuning.simulation import CRITERIA, Response
from tuning.tuners import TUNERS, Tuner, make_tuner, register_tuner
from tuning.units import Units

__all__ = [
    "CRITERIA",
    "IMC",
    "OBJECTIVES",
    "PID",
    "TUNERS",
    "Bounds",
    "CompareInterrupted",
    "Config",
    "ConfigError",
    "ControllerSpec",
    "Gains",
    "LinearPlant",
    "Loop",
    "Objective",
    "PiecewiseConstant",
    "Problem",
    "QuarterCar",
    "Response",
    "Result",
    "RunInterrupted",
    "Scenario",
    "TransferFunction",
    "Tuner",
    "Units",
    "closed_loop",
    "compare",
    "constant",
    "load",
    "make_tuner",
    "pid_transfer_function",
    "plant_from_control",
    "plant_from_ss",
    "plant_from_tf",
    "random_bumps",
    "register_objective",
    "register_tuner",
    "resume",
    "simulate",
    "step_scenario",
    "table",
    "tune",
]
__version__ = "0.1.0"
