"""tuning: tune PID controllers by closed-loop optimisation.

The reference plant is the quarter-car active suspension of the paper in
``../shared/paper/active-suspension-pid-imc.md``; any SISO linear plant works.
"""

from tuning.config import Config, ControllerSpec, load
from tuning.controllers import IMC, PID, Gains
from tuning.errors import ConfigError
from tuning.loop import Loop
from tuning.plant import LinearPlant, QuarterCar, TransferFunction, plant_from_ss, plant_from_tf
from tuning.scenario import Scenario
from tuning.signals import PiecewiseConstant, constant, random_bumps, table
from tuning.simulate import CRITERIA, Response, simulate

__all__ = [
    "CRITERIA",
    "IMC",
    "PID",
    "Config",
    "ConfigError",
    "ControllerSpec",
    "Gains",
    "LinearPlant",
    "Loop",
    "PiecewiseConstant",
    "QuarterCar",
    "Response",
    "Scenario",
    "TransferFunction",
    "constant",
    "load",
    "plant_from_ss",
    "plant_from_tf",
    "random_bumps",
    "simulate",
    "table",
]
__version__ = "0.1.0"
