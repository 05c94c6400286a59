"""Units of a loop's signals, for tables, plots and messages.

A loop's output ``y`` and control input ``u`` have units that depend on the plant: the paper's
suspension measures a deflection in m and drives a force in N, a generic transfer function has
whatever units its user had in mind. Every derived unit (the gain Kc, the integrals ISE ... ITAE)
follows from those two.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Units:
    """Units of the output ``y`` and the control input ``u``; ``""`` for dimensionless.

    Parameters
    ----------
    y : str
        Unit of the controlled output, e.g. ``"m"``.
    u : str
        Unit of the control input, e.g. ``"N"``.
    """

    y: str = ""
    u: str = ""

    @property
    def kc(self) -> str:
        """Unit of the proportional gain Kc: u per y (``"N/m"``; ``"1/m"``, ``"N"`` or ``""``)."""
        if self.u and self.y:
            return f"{self.u}/{self.y}"
        if self.y:
            return f"1/{self.y}"
        return self.u

    def of(self, criterion: str) -> str:
        """Unit of a criterion of `tuning.simulation.CRITERIA` (``"ise"`` → ``"m²·s"``)."""
        y2 = f"{self.y}²" if self.y else ""
        table = {
            "overshoot": "%",
            "peak_time": "s",
            "rise_time": "s",
            "rise_time_first": "s",
            "settling_time": "s",
            "steady_state_error": self.y,
            "ise": _join(y2, "s"),
            "iae": _join(self.y, "s"),
            "itse": _join(y2, "s²"),
            "itae": _join(self.y, "s²"),
            "max_force": self.u,
        }
        return table.get(criterion, "")


def _join(a: str, b: str) -> str:
    return f"{a}·{b}" if a else b


#: the paper's suspension: deflection Zs − Zus in m, actuator force in N
SUSPENSION = Units("m", "N")
