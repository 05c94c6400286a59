"""Classical tuning rules from the loop's ultimate gain and period."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np

from tuning.controllers import Gains
from tuning.errors import ConfigError
from tuning.loop import Loop
from tuning.tuners._base import register_tuner


def ultimate_point(loop: Loop) -> tuple[float, float]:
    """Ultimate gain Ku and period Pu (s) of a loop: `Loop.ultimate_point`."""
    return loop.ultimate_point()


# rule tables: (Kc/Ku, τI/Pu, τD/Pu); None where the action is absent
_ZN = {"P": (0.5, None, None), "PI": (0.45, 1 / 1.2, None), "PID": (0.6, 0.5, 0.125)}
_TL = {"PI": (1 / 3.2, 2.2, None), "PID": (1 / 2.2, 2.2, 1 / 6.3)}


@dataclass(frozen=True)
class _Rule:
    """Shared mechanics of the rule-based tuners."""

    controller: Literal["P", "PI", "PID"] = "PID"
    kc_divisor: float = 1.0
    ti_factor: float = 1.0
    table: ClassVar[dict[str, tuple[float, float | None, float | None]]] = {}

    def __post_init__(self) -> None:
        if self.controller not in self.table:
            raise ConfigError(
                f"{self.name}: controller must be one of {', '.join(self.table)} "
                f"(got {self.controller!r})"
            )
        for key in ("kc_divisor", "ti_factor"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int | float) or not v > 0:
                raise ConfigError(f"{self.name}: {key} must be a number > 0 (got {v!r})")

    def gains(self, ku: float, pu: float) -> Gains:
        """The rule's gains for the ultimate point (Ku, Pu), detuned by the options."""
        a, b, c = self.table[self.controller]
        ti = None if b is None else b * pu * self.ti_factor
        td = None if c is None else c * pu
        return Gains(a * ku / self.kc_divisor, ti, td)

    def tune(self, problem, rng: np.random.Generator) -> Gains:
        """Compute the rule's gains and score them once."""
        ku, pu = ultimate_point(problem.loop)
        g = self.gains(ku, pu)
        problem.evaluate(g.as_row()[None])
        problem.info.update({"ku": ku, "pu": pu})
        return g


@register_tuner("ziegler-nichols")
@dataclass(frozen=True)
class ZieglerNichols(_Rule):
    """Ziegler–Nichols ultimate-gain rule (P, PI, PID); detuning options as in the paper.

    Parameters
    ----------
    controller : {"P", "PI", "PID"}
    kc_divisor : float
        Divide Kc by this (the paper: 100).
    ti_factor : float
        Multiply τI by this (the paper: 10).
    """

    table: ClassVar = _ZN


@register_tuner("tyreus-luyben")
@dataclass(frozen=True)
class TyreusLuyben(_Rule):
    """Tyreus–Luyben ultimate-gain rule (PI, PID): Kc = Ku/3.2 or Ku/2.2, τI = 2.2 Pu.

    Parameters
    ----------
    controller : {"PI", "PID"}
    kc_divisor : float
        Divide Kc by this.
    ti_factor : float
        Multiply τI by this.
    """

    table: ClassVar = _TL
