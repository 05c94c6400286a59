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

    def __post_init__(self) -> None:
        from tuning.errors import ConfigError

        for key in ("y", "u"):
            value = getattr(self, key)
            if not isinstance(value, str) or not value.isprintable() or len(value) > 40:
                raise ConfigError(
                    f"units.{key} must be a short printable unit such as 'm' (got {value!r})"
                )

    @property
    def kc(self) -> str:
        """Unit of the proportional gain Kc: u per y (``"N/m"``; ``"1/m"``, ``"N"`` or ``""``)."""
        u, y = _group(self.u), _group(self.y)
        if u and y:
            return f"{u}/{y}"
        if y:
            return f"1/{y}"
        return self.u

    def of(self, criterion: str) -> str:
        """Unit of a criterion of `tuning.simulation.CRITERIA` (``"ise"`` → ``"m²·s"``)."""
        y2 = f"{_group(self.y)}²" if self.y else ""
        table = {
            "overshoot": "%",
            "peak_time": "s",
            "rise_time": "s",
            "rise_time_first": "s",
            "settling_time": "s",
            "steady_state_error": self.y,
            "ise": _join(y2, "s"),
            "iae": _join(_group(self.y), "s"),
            "itse": _join(y2, "s²"),
            "itae": _join(_group(self.y), "s²"),
            "max_force": self.u,
        }
        return table.get(criterion, "")


def _group(unit: str) -> str:
    """A unit that is a product or quotient in parentheses, so that it composes: (N/m)²."""
    return f"({unit})" if any(c in unit for c in "/·* ") or unit.endswith("²") else unit


def _join(a: str, b: str) -> str:
    return f"{a}·{b}" if a else b


#: the paper's suspension: deflection Zs − Zus in m, actuator force in N
SUSPENSION = Units("m", "N")
